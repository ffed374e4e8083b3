"""Results: an append-only journal of finished cases and the HDF5 file built from it.

Crash safety without trusting HDF5 to survive a SIGKILL mid-write:

* every finished case is appended to ``<output>.journal`` as one JSON line and
  fsync'd — a case is in the journal whole or not at all (a torn last line is
  dropped on reading);
* the HDF5 file is rewritten from the journal into a temporary file and moved
  into place with an atomic rename, at most every 10 s during a run and at the end,
  so the file on disk is always a complete, readable campaign file;
* a rerun reads the journal and skips every case already there; a spec that
  adds grid values extends the file, one whose fixed settings (test function,
  precision, …) differ is refused unless forced.

HDF5 layout (``FORMAT_VERSION``): root attributes are the provenance
(format and package versions, campaign name, spec TOML verbatim and its
SHA-256, creation time, git commit where known, MPI size, hostname);
``/cases/<case_id>`` holds every parameter, realised geometry, metric, timing
and neighbour statistic as attributes; ``/table`` has one row per case (a
compound dataset) for fast reduction.
"""

from __future__ import annotations

import errno
import json
import os
import re
import socket
import time
from pathlib import Path

import numpy as np

from . import __version__
from .scenes import DEFAULT_SCENE

__all__ = ["Journal", "write_hdf5", "read_cases", "merge_files", "FORMAT_VERSION", "StoreError"]

FORMAT_VERSION = 1
CASE_SECTIONS = ("params", "geometry", "metrics", "timings", "neighbours")
REQUIRED_METRICS = ("l2", "l2_relative", "linf", "l2_smoothing", "l2_discretisation")
ROOT_ATTRS = ("format_version", "sphstudy_version", "campaign", "spec_toml", "spec_sha256",
              "created", "git_commit", "mpi_size", "hostname")  # fmt: skip


class StoreError(ValueError):
    """A result file or journal that cannot be used for this campaign."""


def _git_commit() -> str:
    from .resources import checkout_commit

    return checkout_commit()


class Journal:
    """Append-only record of finished cases, keyed by case id (rank 0 only).

    A journal belongs to one set of fixed campaign settings (test function,
    precision, dimension, …): a spec that only adds grid values extends it, a
    spec with other fixed settings is refused.
    """

    def __init__(self, output: Path, settings: dict, defaults: dict | None = None):
        self.path = Path(str(output) + ".journal")
        self.settings = json.loads(json.dumps(settings))
        # a setting newer than a journal is taken at its default there, so adding a
        # setting to sphstudy does not orphan the result files written before it
        self.defaults = json.loads(json.dumps(defaults or {}))
        self.records = {}
        if self.path.exists():
            self._read()

    def _read(self) -> None:
        lines = self.path.read_bytes().split(b"\n")
        good = 0
        for i, raw in enumerate(lines):
            if not raw.strip():
                continue
            try:
                record = json.loads(raw)
            except json.JSONDecodeError:
                if i == len(lines) - 1 or not any(x.strip() for x in lines[i + 1 :]):
                    break  # a torn last line from a kill mid-write: that case is not done
                raise StoreError(f"{self.path}: line {i + 1} is corrupt") from None
            if "header" in record:
                theirs = record["header"].get("settings", {})
                keys = set(theirs) | set(self.settings)
                old = {k: theirs.get(k, self.defaults.get(k)) for k in keys}
                new = {k: self.settings.get(k, self.defaults.get(k)) for k in keys}
                if old != new:
                    diff = sorted(k for k in keys if old[k] != new[k])
                    changes = ", ".join(f"{k}: {old[k]!r} -> {new[k]!r}" for k in diff)
                    raise StoreError(
                        f"{self.path} was written with other fixed settings ({changes}); "
                        "use --force to start it again, or write a new file with -o"
                    )
            else:
                self.records[record["case_id"]] = record
            good += len(raw) + 1
        with open(self.path, "r+b") as fh:  # drop the torn tail so appends stay well formed
            fh.truncate(good)

    def start(self, header: dict) -> None:
        if not self.path.exists():
            self._append({"header": header | {"settings": self.settings}})

    def _append(self, record: dict) -> None:
        with open(self.path, "ab") as fh:
            fh.write(json.dumps(record, default=float).encode() + b"\n")
            fh.flush()
            os.fsync(fh.fileno())

    def add(self, record: dict) -> None:
        self._append(record)
        self.records[record["case_id"]] = record


def _attr(value):
    if value is None:
        return "none"
    if isinstance(value, list | tuple):
        return np.asarray(value)
    return value


def write_hdf5(output: Path, campaign, journal: Journal, mpi_size: int) -> None:
    """Rewrite the campaign file from the journal, atomically (temp file + rename).

    Raises
    ------
    OSError
        The write failed (a full disk, a read-only directory); the partial
        temporary file is removed so it does not hold the space, and the previous
        campaign file, if any, is untouched.
    """
    output = Path(output)
    tmp = output.with_name(output.name + ".tmp")
    try:
        _write_hdf5(output, tmp, campaign, journal, mpi_size)
    except (OSError, RuntimeError) as exc:  # h5py reports a failed flush as RuntimeError
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno:
            raise
        found = re.search(r"errno = (\d+)", str(exc))
        code = int(found.group(1)) if found else errno.EIO
        raise OSError(code, os.strerror(code), str(tmp)) from exc


def _write_hdf5(output, tmp, campaign, journal, mpi_size) -> None:
    import h5py

    with h5py.File(tmp, "w") as f:
        f.attrs.update({
            "format_version": FORMAT_VERSION, "sphstudy_version": __version__,
            "campaign": campaign.name, "spec_toml": campaign.source,
            "spec_sha256": campaign.spec_hash,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "git_commit": _git_commit(),
            "mpi_size": mpi_size, "hostname": socket.gethostname(),
        })  # fmt: skip
        cases = f.create_group("cases")
        rows = []
        for case_id, rec in sorted(journal.records.items()):
            g = cases.create_group(case_id)
            g.attrs["name"] = rec["name"]
            g.attrs["status"] = rec["status"]
            g.attrs["reason"] = rec.get("reason", "")
            for section in CASE_SECTIONS:
                sub = g.create_group(section)
                for key, value in rec.get(section, {}).items():
                    sub.attrs[key] = _attr(value)
            p, m, geom = rec["params"], rec["metrics"], rec["geometry"]
            # a scene that fixes an axis itself (a snapshot's spacing) has the realised value
            # or NaN (no disorder parameter), and seed -1 (no seeded disorder)
            # (the smoothing axes at their defaults where a case leaves them out; no grading
            # off the graded scene: NaN)
            rows.append((case_id, rec["name"], p.get("scene", DEFAULT_SCENE), p["kernel"],
                         p["estimator"], p.get("dx_over_h", geom["dx_over_h"]),
                         geom["h_over_lambda"], p["h_over_lambda"],
                         p.get("sigma_over_dx", np.nan), p.get("seed", -1),
                         p.get("h_rule", "scene"), p.get("h_form", "gather"),
                         p.get("grading", np.nan), m["l2"], m["linf"],
                         m["l2_smoothing"], m["l2_discretisation"]))  # fmt: skip
        dtype = [("case_id", "S16"), ("name", "S160"), ("scene", "S24"), ("kernel", "S24"),
                 ("estimator", "S16"), ("dx_over_h", "f8"), ("h_over_lambda", "f8"),
                 ("h_over_lambda_requested", "f8"), ("sigma_over_dx", "f8"), ("seed", "i8"),
                 ("h_rule", "S16"), ("h_form", "S16"), ("grading", "f8"),
                 ("l2", "f8"), ("linf", "f8"), ("l2_smoothing", "f8"),
                 ("l2_discretisation", "f8")]  # fmt: skip
        f.create_dataset("table", data=np.array(rows, dtype=dtype))
    os.replace(tmp, output)


def read_cases(path) -> dict:
    """Case id → record dict from a campaign file; refuses other format versions."""
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise StoreError(f"cannot read result file {path}: {exc}") from None
    with f:
        missing = [a for a in ROOT_ATTRS if a not in f.attrs]
        if missing:
            raise StoreError(f"{path} is not a sphstudy result file (missing {missing})")
        if int(f.attrs["format_version"]) != FORMAT_VERSION:
            raise StoreError(f"{path} has format version {f.attrs['format_version']}; this "
                             f"sphstudy reads version {FORMAT_VERSION}")  # fmt: skip
        out = {}
        for case_id, g in f["cases"].items():
            missing = [s for s in CASE_SECTIONS if s not in g]
            if "metrics" in g:
                missing += [m for m in REQUIRED_METRICS if m not in g["metrics"].attrs]
            if missing:
                raise StoreError(f"{path}: case {case_id} lacks {missing}; the file is damaged")
            out[case_id] = {s: dict(g[s].attrs) for s in g} | {
                "name": str(g.attrs["name"]), "status": str(g.attrs.get("status", "unknown")),
                "reason": str(g.attrs.get("reason", "")),
                "case_id": case_id}
        return out


def merge_files(inputs, output) -> int:
    """Merge the journals of result files of one campaign spec into ``output``."""
    import h5py

    from .spec import SETTING_DEFAULTS, parse_spec

    specs = []
    for path in inputs:
        try:
            with h5py.File(path, "r") as f:
                specs.append((str(f.attrs["spec_toml"]), int(f.attrs["mpi_size"])))
        except (OSError, KeyError):
            raise StoreError(f"{path} is not a readable sphstudy result file") from None
    if len({s for s, _ in specs}) != 1:
        raise StoreError("the files come from different campaign specs; merge refused")
    campaign = parse_spec(specs[0][0])
    merged = Journal(Path(output), campaign.fixed_settings, SETTING_DEFAULTS)
    merged.start({"campaign": campaign.name, "cases": len(campaign.cases)})
    for path in inputs:
        for case_id, record in Journal(Path(path), campaign.fixed_settings,
                                       SETTING_DEFAULTS).records.items():  # fmt: skip
            if case_id not in merged.records:
                merged.add(record)
    write_hdf5(Path(output), campaign, merged, max(m for _, m in specs))
    return len(merged.records)
