"""Generated passes: where they are written, that the text is the pass, and what it fixes."""

import numpy as np

from sphstudy.core import passes
from sphstudy.core.kernels import get_kernel


def test_a_new_specialisation_is_written_to_the_pass_cache_once(tmp_path, monkeypatch):
    # given a pass cache of its own (a fresh directory) and no pass loaded in this process
    monkeypatch.setenv("SPHSTUDY_PASS_CACHE", str(tmp_path / "passes"))
    monkeypatch.setattr(passes, "_LOADED", {})
    kernels = [get_kernel("poly7"), get_kernel("cubic")]
    # when a 2D float32 gradient pass for two kernels is asked for twice
    first = passes.gradient_pass(kernels, 2, True, np.float32)
    again = passes.gradient_pass(kernels, 2, True, np.float32)
    # then one module holding exactly the generated text was written there, and the second
    # request is the same compiled function
    files = list((tmp_path / "passes").glob("gradient_pass_*.py"))
    tables = [k.table(2, np.float32) for k in kernels]
    assert len(files) == 1
    assert files[0].read_text() == passes.gradient_source(tables, 2, True, np.float32)
    assert first is again


def test_the_source_fixes_the_kernels_pieces_and_sums_it_was_asked_for():
    # given the cubic spline's table in 3D
    table = get_kernel("cubic").table(3, np.float64)
    # when the source of its standard-only pass and of its pass with Σ V ∇W are written
    only_g = passes.gradient_source([table], 3, False, np.float64)
    with_s = passes.gradient_source([table], 3, True, np.float64)
    # then each piece's derivative coefficients are literals (no table is read at run
    # time), the piece boundary q = 1 is a literal, and Σ V ∇W is summed only when asked
    for coefficient in table.dcoef[0][:3]:
        assert f"F({float(coefficient)!r})" in only_g
    assert "q < F(1.0)" in only_g and "edges" not in only_g
    assert "s_G1_0_0" not in only_g and "s_G1_0_0 +=" in with_s


def test_symmetric_tensors_are_summed_once_per_independent_entry():
    # given the corrected and rk1 gradients' needs in 3D
    from sphstudy.core.contract import NEED_BITS

    table = get_kernel("cubic").table(3, np.float64)
    flags = NEED_BITS["shepard"] | NEED_BITS["matrix"] | NEED_BITS["rk"]
    # when their pass's source is written
    source = passes.full_source([table], 3, flags, np.float64)
    # then M, m2 and H have 6 registers each (of 9 entries) and the third moment 10 (of 27)
    for name, count in (("M", 6), ("m2", 6), ("H", 6), ("T", 10)):
        registers = {line.split("=")[0].strip() for line in source.splitlines()
                     if line.strip().startswith(f"s_{name}_") and line.strip().endswith("= zero")}
        assert len(registers) == count, (name, sorted(registers))


def test_a_specialised_pass_finishes_through_the_registrys_functions_and_names_their_source():
    # given every need bit of the contract a pass at one h takes (every sum but ∂W/∂h's,
    # which needs an h per particle) in 2D
    from sphstudy.core import contract, estimators
    from sphstudy.core.sum_source import declarations_digest

    table = get_kernel("cubic").table(2, np.float64)
    flags = sum(contract.NEED_BITS.values()) & ~contract.NEED_DWDH
    # when the specialised general pass's source is written
    source = passes.full_source([table], 2, flags, np.float64)
    # then, as some of them invert a matrix, it calls the finishing module that every pass
    # shares (compiled once), under the digest of the finishing functions' source, the
    # contract's and the registry's (a change there is a new pass)
    assert "finish_target = shared_finishing()" in source
    assert f"# declarations {declarations_digest()}" in source
    finishing = passes.shared_finishing_source()
    assert f"# declarations {declarations_digest()}" in finishing
    # and the only names of the package that module imports are the finishing functions the
    # registry names, every estimator's
    imports = sorted(line.split(" import ")[1].split(" as ")[0]
                     for line in finishing.splitlines() if line.startswith("from sphstudy"))
    named = [e.finish.split(":")[1] for e in (*estimators.GRADIENTS.values(),
                                              *estimators.LAPLACIANS.values())]  # fmt: skip
    assert imports == sorted(named)
    # and the finishing offsets that pass is given start below 0 for the one estimator those
    # sums do not serve (standard_gradh, which reads ∂W/∂h): it skips it
    offsets = contract.finishing_offsets(2, flags)
    rows = [e.name for _, _, e in contract.finishing_entries()]
    assert [rows[r] for r in range(len(rows)) if offsets[r, 0] < 0] == ["standard_gradh"]
    # and its scratch rows are the contract's layout and work shape
    assert f"acc = np.zeros((1, {contract.layout(2, flags)[1]}), dtype=F)" in source
    assert f"work = np.zeros({contract.WORK_SHAPE}, dtype=F)" in source


_COMPILE_ONE_PASS = """
import sys
import numpy as np
from sphstudy.core.kernels import get_kernel
from sphstudy.core.operators import evaluate
from sphstudy.core.passes import _LOADED
rng = np.random.default_rng(0)
positions = rng.random((200, 2))
evaluate(positions, 50, np.full(200, 1 / 200), positions[:, 0], [get_kernel("quintic")], 0.1,
         ("standard",), dtype=np.float32)
(compiled,) = [p for p in _LOADED.values() if p.py_func.__name__ == "gradient_pass"]
print(sum(compiled.dispatcher.stats.cache_misses.values()))
"""


def test_processes_asking_for_one_new_pass_at_once_compile_it_once(tmp_path):
    # given an empty pass cache, and two interpreters started together that each need the
    # same pass (as the ranks of a job do).  numba files a function's cache by its source
    # file's directory (beside it, or under NUMBA_CACHE_DIR by that directory's path), so
    # the pass is new to both while the package's own functions keep the suite's cache (a
    # new NUMBA_CACHE_DIR had both compile all of those too: 12 s of a warm suite)
    import os
    import subprocess
    import sys

    env = dict(os.environ, SPHSTUDY_PASS_CACHE=str(tmp_path / "passes"))
    procs = [subprocess.Popen([sys.executable, "-c", _COMPILE_ONE_PASS], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]  # fmt: skip
    outputs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err[-2000:] for _, err in outputs]
    # then one of them compiled it and the other loaded what the first wrote
    misses = sorted(int(out.split()[-1]) for out, _ in outputs)
    assert misses == [0, 1]
