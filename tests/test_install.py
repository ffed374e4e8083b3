"""A pip-installed sphstudy does what a checkout does, and a missing extra says which to install.

The wheel test builds the wheel, installs it into a fresh virtual environment (its
dependencies come from the test's own environment through a .pth file, so nothing is
downloaded but the build backend) and runs the commands a cluster user runs from a
directory outside the checkout.
"""

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from sphstudy import cli
from sphstudy.campaign import resources
from sphstudy.core import extras

ROOT = Path(__file__).resolve().parents[1]


def _without(monkeypatch, module):
    """Make ``import module`` fail inside sphstudy.core.extras.require, as if not installed."""
    real = extras.importlib.import_module

    def fake(name, *args):
        if name.split(".")[0] == module:
            raise ModuleNotFoundError(f"No module named '{module}'")
        return real(name, *args)

    monkeypatch.setattr(extras.importlib, "import_module", fake)


def test_plot_without_matplotlib_names_the_extra_in_one_line(monkeypatch, tmp_path, capsys):
    # given a result file of a tiny campaign, and no matplotlib
    result = tmp_path / "r.h5"
    spec = tmp_path / "tiny.toml"
    # (the kernel, dimension and estimators of test_extending's campaign: its passes)
    spec.write_text('[campaign]\nname = "tiny"\ndim = 1\n[grid]\nkernel = ["cubic"]\n'
                    'dx_over_h = [0.5]\nh_over_lambda = [0.1, 0.05]\nsigma_over_dx = [0.1]\n'
                    'estimator = ["standard", "corrected"]\n')
    assert cli.main(["run", str(spec), "-o", str(result)]) == 0
    capsys.readouterr()
    _without(monkeypatch, "matplotlib")
    # when it is plotted
    code = cli.main(["plot", str(result), "-o", str(tmp_path / "figs")])
    # then the command fails with exit code 2 and one line that names the extra
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "\n" not in err and 'pip install "sphstudy[plot]"' in err and "matplotlib" in err


def test_reading_a_phantom_dump_without_sarracen_names_the_extra(monkeypatch):
    from sphstudy.particles import snapshots

    _without(monkeypatch, "sarracen")
    with pytest.raises(extras.MissingExtra, match=r'pip install "sphstudy\[snapshots\]"'):
        snapshots._import_sarracen()


def test_shipped_files_are_package_data_found_through_the_import_system():
    # given the package as installed (editable here)
    campaigns, slurm = resources.shipped_dir("campaigns"), resources.shipped_dir("slurm")
    # then every campaign of the checkout and every template is found there, once
    assert {p.name for p in campaigns.glob("*.toml")} == {
        p.name for p in (ROOT / "campaigns").glob("*.toml")}
    assert {"campaign.sbatch", "array.sbatch", "merge.sbatch"} <= {p.name for p in
                                                                  slurm.glob("*.sbatch")}
    assert campaigns.resolve() == (ROOT / "campaigns").resolve()  # one source, linked
    with pytest.raises(ValueError, match=r"no shipped campaign 'nope'; allowed: .*\bdemo\b"):
        resources.campaign_path("nope")


@pytest.mark.slow
def test_a_wheel_installed_outside_the_checkout_runs_submits_plots_and_finds_the_studies(tmp_path):
    # given the wheel, installed into a fresh environment that borrows the dependencies
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels),
                    str(ROOT)], check=True, timeout=600)  # fmt: skip
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    where = "import sysconfig; print(sysconfig.get_path('purelib'))"
    site = Path(subprocess.run([str(venv / "bin" / "python"), "-c", where], capture_output=True,
                               text=True, check=True).stdout.strip())  # fmt: skip
    (site / "borrowed.pth").write_text(sysconfig.get_path("purelib") + "\n")
    wheel = next(wheels.glob("sphstudy-*.whl"))
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--no-deps", "-q",
                    str(wheel)], check=True, timeout=300)  # fmt: skip
    work = tmp_path / "project"
    work.mkdir()
    # (the borrowed MPI wheel's library lives under the test environment's prefix)
    libs = os.pathsep.join(filter(None, [str(Path(sys.prefix) / "lib"),
                                         os.environ.get("LD_LIBRARY_PATH")]))
    env = dict(os.environ, OMP_NUM_THREADS="1", LD_LIBRARY_PATH=libs)
    env.pop("PYTHONPATH", None)
    sphstudy = str(venv / "bin" / "sphstudy")

    def run(*args, timeout=600):
        proc = subprocess.run([sphstudy, *args], cwd=work, env=env, capture_output=True,
                              text=True, timeout=timeout)  # fmt: skip
        assert proc.returncode == 0, (args, proc.stderr[-2000:])
        return proc.stdout

    # when a user starts from a shipped spec and runs every command from their directory
    assert "sphstudy 0.1.0" in run("--version")
    run("campaigns", "copy", "demo", ".")
    run("run", "demo.toml", "-o", "results/demo.h5", "--quiet")
    run("plot", "results/demo.h5", "-o", "figures")
    dry = run("submit", "demo.toml", "--dry-run")
    # (the report reads every study's campaign through the package: each one, and its quick
    # variant, resolved from the installed files; the quick report itself runs from the
    # checkout in test_report.py — a second whole one here cost 8 of CI's 30 minutes)
    probe = ("from sphstudy.report.build import STUDIES, campaign_text\n"
             "from sphstudy.campaign.spec import parse_spec\n"
             "names = [n for names, _ in STUDIES for n in names]\n"
             "for n in names:\n"
             "    assert parse_spec(campaign_text(n, True)).name == n + '_quick', n\n"
             "print(len(names), 'study campaigns')")
    proc = subprocess.run([str(venv / "bin" / "python"), "-c", probe], cwd=work, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0 and "study campaigns" in proc.stdout, proc.stderr[-2000:]
    # then each found its files in the installed package, not in a checkout
    installed = run("campaigns", "list")
    assert str(site) in installed and str(ROOT) not in installed
    assert "#SBATCH" in dry
    assert list((work / "figures").glob("*.png"))
