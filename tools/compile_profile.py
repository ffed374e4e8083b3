"""A pytest plugin: where the suite's numba compile time goes (from empty caches).

numba fires a ``numba:compile`` event around every compile that its on-disk cache did not
serve; this plugin sums the outermost ones per test and the inclusive ones per dispatcher
and writes one JSON line per test to ``$COMPILE_PROFILE`` (each xdist worker appends its
own lines), then :func:`main` prints the totals.

    PYTHONPATH=tools COMPILE_PROFILE=/tmp/prof.jsonl .venv/bin/python -m pytest -p compile_profile
    .venv/bin/python tools/compile_profile.py /tmp/prof.jsonl
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections import defaultdict

_STATE = threading.local()
_PER_TEST: dict = defaultdict(float)
_PER_DISPATCHER: dict = defaultdict(float)


def _listener():
    from numba.core import event

    class Listener(event.Listener):
        def on_start(self, ev):
            stack = getattr(_STATE, "stack", None)
            if stack is None:
                stack = _STATE.stack = []
            stack.append(time.perf_counter())

        def on_end(self, ev):
            t0 = _STATE.stack.pop()
            took = time.perf_counter() - t0
            dispatcher = ev.data.get("dispatcher")
            name = getattr(getattr(dispatcher, "py_func", None), "__qualname__", "?")
            module = getattr(getattr(dispatcher, "py_func", None), "__module__", "?")
            _PER_DISPATCHER[f"{module}.{name}"] += took
            if not _STATE.stack:
                _PER_TEST["outermost"] += took

    return Listener()


def pytest_configure(config):
    from numba.core import event

    event.register("numba:compile", _listener())


def pytest_runtest_protocol(item, nextitem):
    _PER_TEST.clear()
    _PER_DISPATCHER.clear()


def pytest_runtest_logfinish(nodeid, location):
    path = os.environ.get("COMPILE_PROFILE")
    if not path:
        return
    with open(path, "a") as out:
        out.write(json.dumps({"test": nodeid, "worker": os.environ.get("PYTEST_XDIST_WORKER"),
                              "compile_s": _PER_TEST.get("outermost", 0.0),
                              "dispatchers": dict(_PER_DISPATCHER)}) + "\n")


def main(path: str) -> None:
    rows = [json.loads(line) for line in open(path)]
    total = sum(r["compile_s"] for r in rows)
    print(f"{len(rows)} tests, {total:.0f} s of outermost numba compiles")
    by_disp: dict = defaultdict(float)
    by_kind: dict = defaultdict(float)
    for r in rows:
        for name, s in r["dispatchers"].items():
            by_disp[name] += s
            kind = name.split("sphstudy_generated_")[-1].split("_")[0] if "generated" in name \
                else name.rsplit(".", 1)[0]
            by_kind[kind] += s
    print("\nslowest tests (compile s):")
    for r in sorted(rows, key=lambda r: -r["compile_s"])[:30]:
        print(f"{r['compile_s']:7.1f}  {r['test']}")
    print("\nby module (inclusive s):")
    for k, s in sorted(by_kind.items(), key=lambda kv: -kv[1])[:30]:
        print(f"{s:7.1f}  {k}")


if __name__ == "__main__":
    main(sys.argv[1])
