"""A real single-node Slurm cluster for the tests, started without systemd.

Debian's ``slurm-wlm`` (22.05) runs as one controller and one node daemon on this
machine: ``slurmctld -D`` and ``slurmd -D`` in the background, with a ``slurm.conf``
naming this host (``NodeAddr=127.0.0.1``), linuxproc process tracking, no task plugin,
``select/cons_tres``, no accounting, ``MpiDefault=pmi2``, ``auth/none`` with
``cred/none`` (22.05 still ships them, so no munge daemon is needed), free ports, and
state, spool, pid files and logs under a temporary directory.  Only the daemons this
module started are stopped, by their process ids; jobs still in its queue are cancelled
first so that no job step outlives the cluster.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

FINISHED = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY",
            "PREEMPTED", "BOOT_FAIL", "DEADLINE"}  # fmt: skip
PLUGIN_DIRS = [Path(f"/usr/lib/{arch}-linux-gnu/slurm-wlm") for arch in ("x86_64", "aarch64")]


def install_reason() -> str | None:
    """Install slurm-wlm and munge with apt-get when absent; why not, if it cannot be done."""
    if all(shutil.which(c) for c in ("slurmctld", "slurmd", "sbatch")):
        return None
    if shutil.which("apt-get") is None:
        return "Slurm is not installed and there is no apt-get to install slurm-wlm"
    if os.geteuid() != 0:
        return "Slurm is not installed and installing slurm-wlm needs root (apt-get)"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    cmd = ["apt-get", "install", "-y", "-q", "slurm-wlm", "munge"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    if proc.returncode != 0:  # a stale package index: refresh it once and try again
        subprocess.run(["apt-get", "update", "-q"], capture_output=True, env=env, timeout=600)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    if proc.returncode != 0:
        return f"apt-get install slurm-wlm munge failed: {proc.stderr.strip()[-500:]}"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_line(name: str) -> str:
    """This machine as slurmd sees it (``slurmd -C``), so the node is not drained."""
    out = subprocess.run(["slurmd", "-C"], capture_output=True, text=True, timeout=30).stdout
    first = out.splitlines()[0] if out else f"NodeName={name} CPUs={os.cpu_count() or 1}"
    fields = dict(re.findall(r"(\w+)=(\S+)", first))
    fields["NodeName"] = name
    # two tasks at least, so a 2-rank job runs even on a 1-CPU runner (config_overrides)
    fields["CPUs"] = str(max(2, int(fields.get("CPUs", 1))))
    for key in ("Boards", "SocketsPerBoard", "CoresPerSocket", "ThreadsPerCore"):
        fields.pop(key, None)  # let CPUs alone describe the node
    return " ".join(f"{k}={v}" for k, v in fields.items()) + " NodeAddr=127.0.0.1 State=UNKNOWN"


class SlurmCluster:
    """One controller and one node on this host; ``env`` points Slurm's commands at it."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.conf = self.root / "slurm.conf"
        self.env = dict(os.environ, SLURM_CONF=str(self.conf))
        self.daemons = []
        self._logs = []

    def write_conf(self) -> None:
        name = socket.gethostname().split(".")[0]  # hostname -s
        for sub in ("state", "spool", "log"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        plugins = next((d for d in PLUGIN_DIRS if (d / "auth_none.so").exists()), None)
        if plugins is None:
            raise RuntimeError("this Slurm has no auth/none plugin (it left 23.11); the test "
                               "harness would need munge")  # fmt: skip
        r = self.root
        self.conf.write_text(f"""\
ClusterName=sphstudy-test
SlurmctldHost={name}(127.0.0.1)
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
SlurmUser=root
SlurmdUser=root
PluginDir={plugins}
AuthType=auth/none
CredType=cred/none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SlurmdParameters=config_overrides
MpiDefault=pmi2
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
StateSaveLocation={r}/state
SlurmdSpoolDir={r}/spool
SlurmctldPidFile={r}/slurmctld.pid
SlurmdPidFile={r}/slurmd.pid
SlurmctldLogFile={r}/log/slurmctld.log
SlurmdLogFile={r}/log/slurmd.log
ReturnToService=2
KillWait=2
MinJobAge=600
{_node_line(name)}
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
""")

    def start(self, timeout=60.0) -> None:
        """Write the configuration, start both daemons and wait until the node is idle."""
        self.write_conf()
        for daemon in ("slurmctld", "slurmd"):
            log = open(self.root / "log" / f"{daemon}.out", "wb")  # noqa: SIM115 - closed in stop
            self._logs.append(log)
            self.daemons.append(subprocess.Popen(
                [daemon, "-D", "-f", str(self.conf)], stdout=log, stderr=subprocess.STDOUT,
                env=self.env, start_new_session=True))  # fmt: skip
        deadline = time.time() + timeout
        while time.time() < deadline:
            if any(p.poll() is not None for p in self.daemons):
                break
            state = self.run("sinfo", "-h", "-o", "%t", check=False).stdout.strip()
            if state == "idle":
                return
            time.sleep(0.3)
        self.stop()
        raise RuntimeError(f"the Slurm node did not become idle within {timeout:.0f} s:\n"
                           + self.logs())  # fmt: skip

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}"
                         for p in sorted((self.root / "log").glob("*")))  # fmt: skip

    def run(self, *cmd, check=True) -> subprocess.CompletedProcess:
        """A Slurm command (or any command) against this cluster."""
        proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True,
                              env=self.env, timeout=120)  # fmt: skip
        if check and proc.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, cmd))} failed: {proc.stderr}")
        return proc

    def jobs(self, job_id) -> list[dict]:
        """``scontrol show job`` of a job (every task of an array), one dict each."""
        out = self.run("scontrol", "show", "job", "-o", job_id, check=False).stdout
        return [dict(re.findall(r"(\w+)=(\S*)", line)) for line in out.splitlines() if line]

    def wait(self, job_id, timeout=180.0, until=FINISHED) -> list[dict]:
        """Poll until every task of ``job_id`` is in a state of ``until``; their records."""
        deadline = time.time() + timeout
        while True:
            jobs = self.jobs(job_id)
            if jobs and all(j.get("JobState") in until for j in jobs):
                return jobs
            if time.time() > deadline:
                raise TimeoutError(f"job {job_id} not {sorted(until)} after {timeout:.0f} s: "
                                   f"{[(j.get('JobId'), j.get('JobState')) for j in jobs]}")
            time.sleep(0.2)

    def stop(self) -> None:
        """Cancel this cluster's jobs, then stop the two daemons started here (by pid)."""
        if self.daemons and all(p.poll() is None for p in self.daemons):
            ids = self.run("squeue", "-h", "-o", "%i", check=False).stdout.split()
            if ids:
                self.run("scancel", *ids, check=False)
                deadline = time.time() + 30
                while time.time() < deadline and self.run(
                        "squeue", "-h", "-o", "%i", check=False).stdout.strip():  # fmt: skip
                    time.sleep(0.3)
        for proc in reversed(self.daemons):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=15)
        self.daemons = []
        for log in self._logs:
            log.close()
        self._logs = []
