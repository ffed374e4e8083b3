"""A pytest plugin: where the suite's numba compile time goes (from empty caches).

numba fires a ``numba:compile`` event around every compile that its on-disk cache did not
serve; this plugin sums the outermost ones per test and the inclusive ones per dispatcher
and writes one JSON line per test to ``$COMPILE_PROFILE`` (each xdist worker appends its
own lines), then :func:`main` prints the totals.  It also records which generated passes
each test calls, so that :func:`main` can name the passes only one test calls: a fresh
suite pays each of those for that test alone.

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

import pytest

_STATE = threading.local()
_PER_TEST: dict = defaultdict(float)
_PER_DISPATCHER: dict = defaultdict(float)
_USED: set = set()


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

    from sphstudy.core import passes

    event.register("numba:compile", _listener())
    call = passes._CompiledOnce.__call__

    def recording(self, *args):
        _USED.add(self.dispatcher.py_func.__module__)
        return call(self, *args)

    passes._CompiledOnce.__call__ = recording


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Around each test, in the process that runs it (under xdist a worker: the controller,
    which runs none, writes nothing)."""
    _PER_TEST.clear()
    _PER_DISPATCHER.clear()
    _USED.clear()
    yield
    path = os.environ.get("COMPILE_PROFILE")
    if not path:
        return
    with open(path, "a") as out:
        out.write(json.dumps({"test": item.nodeid,
                              "worker": os.environ.get("PYTEST_XDIST_WORKER"),
                              "compile_s": _PER_TEST.get("outermost", 0.0),
                              "dispatchers": dict(_PER_DISPATCHER),
                              "passes": sorted(_USED)}) + "\n")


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
    users: dict = defaultdict(set)
    for r in rows:
        for module in r.get("passes", []):
            users[module].add(r["test"])
    # each pass only one test calls, with its compile seconds (its dispatchers summed;
    # 0 where the cache served it)
    alone = {module: 0.0 for module, tests in users.items() if len(tests) == 1}
    for name, s in by_disp.items():
        if name.rsplit(".", 1)[0] in alone:
            alone[name.rsplit(".", 1)[0]] += s
    print(f"\n{len(users)} generated passes called, {len(alone)} by one test only "
          f"({sum(alone.values()):.0f} s of their compiles):")
    for module, s in sorted(alone.items(), key=lambda kv: -kv[1]):
        print(f"{s:7.1f}  {next(iter(users[module]))}")

if __name__ == "__main__":
    main(sys.argv[1])
