"""A real single-node SLURM cluster on localhost, for the tests: munged, slurmctld and slurmd.

Everything lives in one folder (configuration, munge key and socket, state,
spool, logs, pid files); the daemons run in the foreground as children of
this process, so :meth:`LocalCluster.stop` ends exactly the processes it
started, by their pid. Clients find the cluster through ``SLURM_CONF``,
which :meth:`LocalCluster.start` sets in ``os.environ`` (and ``stop``
restores). The node is this machine as ``slurmd -C`` reports it (its
cores and memory). ``tests/slurm/install.sh`` installs the Debian packages.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd")


class ClusterError(RuntimeError):
    """The cluster did not come up (the message names the log to read)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _which(name: str) -> str:
    for folder in ("", "/usr/sbin/", "/usr/bin/", "/sbin/"):
        path = shutil.which(name) if not folder else folder + name
        if path and os.access(path, os.X_OK):
            return path
    raise ClusterError(f"{name} is not installed: run tests/slurm/install.sh (make test-slurm does)")


def node_line() -> dict[str, str]:
    """This machine as a SLURM node: ``slurmd -C``'s first line as fields."""
    out = subprocess.run([_which("slurmd"), "-C"], capture_output=True, text=True, check=True).stdout
    return dict(field.split("=", 1) for field in out.splitlines()[0].split())


def slurm_conf(folder: Path, node: dict[str, str], ports: tuple[int, int], socket_path: Path) -> str:
    host = node["NodeName"]
    hardware = " ".join(f"{k}={node[k]}" for k in ("CPUs", "Boards", "SocketsPerBoard", "CoresPerSocket",
                                                   "ThreadsPerCore", "RealMemory") if k in node)  # fmt: skip
    return f"""\
ClusterName=sgcli-test
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort={ports[0]}
SlurmdPort={ports[1]}
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={socket_path}
StateSaveLocation={folder}/state
SlurmdSpoolDir={folder}/spool
SlurmctldPidFile={folder}/slurmctld.pid
SlurmdPidFile={folder}/slurmd.pid
SlurmctldLogFile={folder}/slurmctld.log
SlurmdLogFile={folder}/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
JobRequeue=1
MinJobAge=3600
KillWait=5
SchedulerParameters=sched_interval=2
NodeName={host} NodeAddr=127.0.0.1 {hardware} State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
"""


class LocalCluster:
    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.processes: dict[str, subprocess.Popen] = {}
        self._saved_env: str | None = None
        self.conf = self.folder / "slurm.conf"

    def log(self, daemon: str) -> Path:
        return self.folder / f"{daemon}.log"

    def _spawn(self, name: str, argv: list[str]) -> None:
        out = open(self.folder / f"{name}.out", "wb")
        self.processes[name] = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)

    def start(self, timeout: float = 90.0) -> LocalCluster:
        """Write the configuration, start the three daemons, wait until the node takes jobs.

        Raises:
            ClusterError: a daemon is missing, exits, or the node is not idle within ``timeout``.
        """
        for sub in ("state", "spool", "munge"):
            (self.folder / sub).mkdir(parents=True, exist_ok=True)
        munge = self.folder / "munge"
        os.chmod(munge, 0o700)
        key, sock = munge / "munge.key", munge / "munge.socket"
        if not key.exists():
            key.write_bytes(os.urandom(1024))
            os.chmod(key, 0o400)
        node = node_line()
        self.conf.write_text(slurm_conf(self.folder, node, (_free_port(), _free_port()), sock))
        self._saved_env = os.environ.get("SLURM_CONF")
        os.environ["SLURM_CONF"] = str(self.conf)
        try:
            self._spawn("munged", [_which("munged"), "--foreground", "--force", f"--key-file={key}", f"--socket={sock}",
                                   f"--pid-file={munge}/munged.pid", f"--log-file={munge}/munged.log",
                                   f"--seed-file={munge}/munged.seed"])  # fmt: skip
            self._wait_for(lambda: sock.exists(), "munged", munge / "munged.log", 20)
            self._spawn("slurmctld", [_which("slurmctld"), "-D", "-i", "-f", str(self.conf)])
            self._wait_for(lambda: self._client_ok(["scontrol", "ping"], "UP"), "slurmctld", self.log("slurmctld"), timeout)
            self._spawn("slurmd", [_which("slurmd"), "-D", "-f", str(self.conf), "-N", node["NodeName"]])
            self._wait_for(lambda: self._client_ok(["sinfo", "--noheader", "--format=%t"], "idle"), "slurmd",
                           self.log("slurmd"), timeout)  # fmt: skip
        except BaseException:
            self.stop()
            raise
        return self

    def _client_ok(self, argv: list[str], needle: str) -> bool:
        result = subprocess.run(argv, capture_output=True, text=True)
        return result.returncode == 0 and needle in result.stdout

    def _wait_for(self, ready, name: str, log: Path, timeout: float) -> None:
        start = time.monotonic()
        while not ready():
            process = self.processes[name]
            if process.poll() is not None:
                raise ClusterError(f"{name} exited with {process.returncode}: {self._tail(name, log)}")
            if time.monotonic() - start > timeout:
                raise ClusterError(f"{name} not ready after {timeout:.0f} s: {self._tail(name, log)}")
            time.sleep(0.5)

    def _tail(self, name: str, log: Path) -> str:
        text = ""
        for path in (self.folder / f"{name}.out", log):
            if path.exists():
                text += path.read_text(errors="replace")[-1500:]
        return text.strip() or f"(nothing in {log})"

    def stop(self) -> None:
        """Cancel the cluster's jobs, then end the daemons this object started (slurmd first), by their pid."""
        if "slurmctld" in self.processes and self.processes["slurmctld"].poll() is None:
            subprocess.run(["scancel", "--me"], capture_output=True)  # this private cluster's jobs only
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline and self._client_ok(["squeue", "--noheader", "--states=running,completing", "--format=%i"], "_"):
                time.sleep(0.5)
        for name in reversed(DAEMONS):
            process = self.processes.pop(name, None)
            if process is None or process.poll() is not None:
                continue
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(10)
        if self._saved_env is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = self._saved_env
