"""A real one-node Slurm cluster on this machine, in a temporary folder, for the cluster tests.

``make test-cluster`` runs sweeps through ``hydra/launcher=submitit_slurm`` on it. By hand::

    eval "$(python -m sabench.cluster.local_slurm start)"   # prints export SLURM_CONF=...
    python -m sabench.run experiment=smoke hydra/launcher=submitit_slurm
    python -m sabench.cluster.local_slurm status
    python -m sabench.cluster.local_slurm stop               # the cluster named by $SLURM_CONF

What ``start`` sets up (Debian's ``slurm-wlm`` and ``munge``, Slurm 22.05; run as root):

- a folder ``sabench-slurm-*`` under the system's temporary folder that holds everything: the
  config ``slurm.conf``, the daemons' state, spool, logs and pid files, and MUNGE's key, socket
  and seed. MUNGE gets a **new key made for this cluster** (1024 random bytes, mode 0400, in the
  folder): the system's ``/etc/munge/munge.key`` and the system's munged are neither read nor
  used; Slurm reaches this munged through ``AuthInfo=socket=...`` in ``slurm.conf``;
- ``munged``, ``slurmctld`` and ``slurmd`` on localhost (127.0.0.1), on two free TCP ports, as
  root; ``ProctrackType=proctrack/linuxproc``, ``TaskPlugin=task/none`` (no cgroups), no
  accounting (``sacct`` does not work: submitit says so in its log and falls back), one
  partition (``local``, the default) with every core of the machine (``CR_CPU``: one CPU per
  job unless a job asks for more), ``KillWait=2`` (a cancelled job is killed 2 s after its
  SIGTERM; Slurm's default is 30 s).

The only environment a client needs is ``SLURM_CONF`` (``start`` prints it, :meth:`LocalSlurm.env`
returns it). ``stop`` cancels every job of the cluster, stops the daemons (and any job step they
left), and removes the folder; it never touches a folder that ``start`` did not make. The
packages are installed only with ``--install`` (``apt-get update``, then ``apt-get install -y
slurm-wlm munge``), and it says so; without them ``start`` names what is missing and how to
install it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from sabench.errors import SabenchError
from sabench.text import plain

#: Debian packages that bring a Slurm with MUNGE authentication.
PACKAGES: tuple[str, ...] = ("slurm-wlm", "munge")
#: The programs the cluster needs, with the package that brings each.
PROGRAMS: dict[str, str] = {
    "munged": "munge",
    "slurmctld": "slurm-wlm",
    "slurmd": "slurm-wlm",
    "sbatch": "slurm-wlm",
    "squeue": "slurm-wlm",
    "scancel": "slurm-wlm",
    "scontrol": "slurm-wlm",
    "sinfo": "slurm-wlm",
}
#: The daemons of a cluster (found by their command line, which names the cluster's folder).
DAEMONS: frozenset[str] = frozenset({"munged", "slurmctld", "slurmd"})
#: The partition of the cluster (the default one).
PARTITION = "local"
#: A file in every folder ``start`` makes; ``stop`` removes no folder without it.
STAMP = ".sabench-local-slurm"
INSTALL_HINT = "apt-get update && apt-get install -y slurm-wlm munge"


class ClusterError(SabenchError):
    """The local cluster cannot be started, reached or stopped (the message says why)."""


def _say(message: str) -> None:
    print(f"sabench.cluster: {message}", file=sys.stderr, flush=True)


def program(name: str) -> str | None:
    """The path of ``name`` on PATH or in the system folders daemons live in (None: absent)."""
    return shutil.which(name) or shutil.which(name, path="/usr/sbin:/sbin:/usr/bin:/bin")


def missing_programs() -> list[str]:
    """The programs of :data:`PROGRAMS` that are not installed."""
    return [name for name in PROGRAMS if program(name) is None]


def install() -> None:
    """Install :data:`PACKAGES` with apt-get (root only), saying so first.

    Raises:
        ClusterError: if this is not root, there is no apt-get, or apt-get fails.
    """
    if os.geteuid() != 0:
        raise ClusterError(f"installing {' and '.join(PACKAGES)} needs root: run `{INSTALL_HINT}`")
    apt = program("apt-get")
    if apt is None:
        raise ClusterError(
            "apt-get not found: install Slurm (slurmctld, slurmd and its clients) and MUNGE with "
            "this system's package manager"
        )
    _say(f"installing {' and '.join(PACKAGES)} with apt-get (missing; installing was asked for)")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in ([apt, "update"], [apt, "install", "-y", *PACKAGES]):
        _say(" ".join(cmd))
        done = subprocess.run(cmd, env=env, check=False, stdout=2)  # stdout stays for `export`
        if done.returncode != 0:
            raise ClusterError(f"`{' '.join(cmd)}` failed with exit status {done.returncode}")
    still = missing_programs()
    if still:
        raise ClusterError(f"apt-get installed {PACKAGES} but {', '.join(still)} still missing")


def require_programs(allow_install: bool) -> None:
    """Make sure every program is there, installing the packages only if ``allow_install``.

    Raises:
        ClusterError: naming what is missing and how to install it.
    """
    missing = missing_programs()
    if not missing:
        return
    if allow_install:
        install()
        return
    packages = sorted({PROGRAMS[name] for name in missing})
    raise ClusterError(
        f"{' and '.join(packages)} not installed (missing: {', '.join(missing)}): install them "
        f"with `{INSTALL_HINT}` (as root), or run this command with --install"
    )


def _free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 now (held open together while they are picked)."""
    with contextlib.ExitStack() as stack:
        ports = []
        for _ in range(n):
            s = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
            s.bind(("127.0.0.1", 0))
            ports.append(int(s.getsockname()[1]))
        return ports


def _memory_mb() -> int:
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2**20
    except (ValueError, OSError):
        return 1024
    return max(256, int(total * 0.9))


def _processes() -> Iterator[tuple[int, int, list[str]]]:
    """``(pid, parent pid, argv)`` of every process that can be read."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        yield int(entry.name), ppid, [a.decode(errors="replace") for a in argv if a]


def _holds(pid: int, folder: Path) -> bool:
    """Whether process ``pid`` has a file under ``folder`` open (a step daemon's log, socket)."""
    root = str(folder)
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return False
    for fd in fds:
        with contextlib.suppress(OSError):
            if os.readlink(fd).startswith(root):
                return True
    return False


def _kill(pids: list[int], timeout: float = 10.0) -> None:
    """SIGTERM ``pids``, then SIGKILL the ones still alive after ``timeout`` seconds."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + timeout
        while pids and time.monotonic() < deadline:
            pids = [p for p in pids if Path(f"/proc/{p}").exists() and not _zombie(p)]
            time.sleep(0.1)
        if not pids:
            return


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@dataclass(frozen=True)
class LocalSlurm:
    """A one-node cluster living in ``folder`` (made by :func:`start`).

    Attributes:
        folder: The cluster's temporary folder.
        node: The node's name (this machine's short host name).
        cpus: The CPUs of the partition.
    """

    folder: Path
    node: str
    cpus: int

    @property
    def conf(self) -> Path:
        """The cluster's slurm.conf."""
        return self.folder / "slurm.conf"

    def env(self) -> dict[str, str]:
        """The environment a Slurm client needs to reach this cluster."""
        return {"SLURM_CONF": str(self.conf)}

    def client(self, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        """Run a Slurm client (``squeue``, ``scancel``...) against this cluster."""
        exe = program(args[0])
        if exe is None:
            raise ClusterError(f"{args[0]} not found")
        return subprocess.run(
            [exe, *args[1:]],
            env={**os.environ, **self.env()},
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )

    def daemons(self) -> dict[int, str]:
        """The daemons of this cluster that run now: ``{pid: name}``."""
        root = str(self.folder)
        return {
            pid: Path(argv[0]).name
            for pid, _, argv in _processes()
            if argv and Path(argv[0]).name in DAEMONS and any(root in a for a in argv[1:])
        }

    def jobs(self) -> list[str]:
        """The ids of the jobs the controller knows that have not ended."""
        done = self.client("squeue", "-h", "-o", "%i", "-t", "PD,R,CG,S,CF,RQ,SI,SO,ST")
        if done.returncode != 0:
            raise ClusterError(f"squeue failed: {done.stderr.strip()}")
        return done.stdout.split()

    def wait_idle(self, timeout: float = 120) -> None:
        """Wait until no job of the cluster is pending, running or completing.

        Raises:
            ClusterError: if some still are after ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        while (left := self.jobs()) and time.monotonic() < deadline:
            time.sleep(0.5)
        if left:
            raise ClusterError(f"jobs {', '.join(left)} still not ended after {timeout:.0f} s")

    def logs(self, lines: int = 15) -> str:
        """The last lines of each daemon's log, for an error message."""
        out = []
        for log in sorted((self.folder / "log").glob("*.log")):
            tail = log.read_text(errors="replace").splitlines()[-lines:]
            out.append(f"--- {log}\n" + "\n".join(tail))
        return "\n".join(out)


def _conf(folder: Path, node: str, cpus: int) -> str:
    munge = folder / "munge"
    ctld_port, slurmd_port = _free_ports(2)
    return f"""\
# A one-node cluster made by python -m sabench.cluster.local_slurm (removed by its stop).
ClusterName=sabench
SlurmctldHost={node}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={munge / "munge.socket.2"}
StateSaveLocation={folder / "state"}
SlurmdSpoolDir={folder / "spool"}
SlurmctldPidFile={folder / "run" / "slurmctld.pid"}
SlurmdPidFile={folder / "run" / "slurmd.pid"}
SlurmctldLogFile={folder / "log" / "slurmctld.log"}
SlurmdLogFile={folder / "log" / "slurmd.log"}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
KillWait=2
SlurmdParameters=config_overrides
NodeName={node} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={_memory_mb()} State=UNKNOWN
PartitionName={PARTITION} Nodes={node} Default=YES MaxTime=INFINITE State=UP
"""


def start(
    *, allow_install: bool = False, cpus: int | None = None, timeout: float = 60
) -> LocalSlurm:
    """Start munged, slurmctld and slurmd in a new temporary folder and wait for the node.

    Args:
        allow_install: Install the packages with apt-get if they are missing (said on stderr).
        cpus: CPUs of the partition (default: every core of this machine).
        timeout: Seconds to wait for the node to be idle.

    Raises:
        ClusterError: if a program is missing, this is not root, or a daemon does not come up
            (with the tail of its log); nothing is left running or on disk then.
    """
    require_programs(allow_install)
    if os.geteuid() != 0:
        raise ClusterError("the local cluster runs slurmd as root: run this command as root")
    if cpus is not None and cpus < 1:
        raise ClusterError(f"cpus must be >= 1 (got {cpus})")
    cpus = cpus or os.cpu_count() or 1
    node = socket.gethostname().split(".")[0]
    folder = Path(tempfile.mkdtemp(prefix="sabench-slurm-"))
    (folder / STAMP).write_text("made by python -m sabench.cluster.local_slurm start\n")
    cluster = LocalSlurm(folder, node, cpus)
    try:
        folder.chmod(0o755)
        for sub in ("state", "spool", "run", "log"):
            (folder / sub).mkdir()
        munge = folder / "munge"
        munge.mkdir()
        munge.chmod(0o755)  # munged wants its socket reachable by every user
        key = munge / "munge.key"
        fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o400)
        with os.fdopen(fd, "wb") as handle:
            handle.write(os.urandom(1024))
        cluster.conf.write_text(_conf(folder, node, cpus))
        env = {**os.environ, **cluster.env()}
        commands = [
            [
                program("munged") or "munged",
                f"--key-file={key}",
                f"--socket={munge / 'munge.socket.2'}",
                f"--pid-file={munge / 'munged.pid'}",
                f"--log-file={folder / 'log' / 'munged.log'}",
                f"--seed-file={munge / 'munged.seed'}",
            ],
            [program("slurmctld") or "slurmctld", "-f", str(cluster.conf)],
            [program("slurmd") or "slurmd", "-f", str(cluster.conf), "-N", node],
        ]
        for cmd in commands:
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                raise ClusterError(
                    f"{Path(cmd[0]).name} did not start (exit status {done.returncode}): "
                    f"{(done.stderr or done.stdout).strip()}\n{cluster.logs()}"
                )
        _wait_node(cluster, timeout)
    except BaseException:
        with contextlib.suppress(ClusterError):  # the first error is the one to report
            stop(folder, quiet=True)
        raise
    return cluster


def _wait_node(cluster: LocalSlurm, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    state = ""
    while time.monotonic() < deadline:
        done = cluster.client("sinfo", "-h", "-N", "-o", "%T", timeout=30)
        state = (done.stdout.strip() or done.stderr.strip() or "no answer").splitlines()[0]
        if done.returncode == 0 and state in ("idle", "mixed", "allocated"):
            return
        time.sleep(0.3)
    raise ClusterError(
        f"the node did not come up within {timeout:.0f} s (last: {state!r})\n{cluster.logs()}"
    )


def _folder_of(folder: Path | None) -> Path:
    """The cluster folder given, or the one of ``$SLURM_CONF``."""
    if folder is None:
        conf = os.environ.get("SLURM_CONF")
        if not conf:
            raise ClusterError(
                "which cluster? give its folder, or set SLURM_CONF as `start` printed it"
            )
        folder = Path(conf).parent
    if not (folder / STAMP).exists():
        raise ClusterError(f"{folder} is not a cluster folder made by `start` (no {STAMP})")
    return folder


def stop(folder: Path, *, quiet: bool = False) -> None:
    """Cancel every job, stop the daemons and what they left running, remove ``folder``.

    Raises:
        ClusterError: if ``folder`` was not made by :func:`start`.
    """
    if not (folder / STAMP).exists():
        raise ClusterError(f"{folder} is not a cluster folder made by `start` (no {STAMP})")
    conf = (folder / "slurm.conf").read_text() if (folder / "slurm.conf").exists() else ""
    node = next((ln.split()[0][9:] for ln in conf.splitlines() if ln.startswith("NodeName=")), "")
    cluster = LocalSlurm(folder, node, 0)
    names = set(cluster.daemons().values())
    if "slurmctld" in names:
        with contextlib.suppress(ClusterError, subprocess.TimeoutExpired):
            jobs = cluster.jobs()
            if jobs:
                if not quiet:
                    _say(f"cancelling {len(jobs)} job(s): {' '.join(jobs)}")
                cluster.client("scancel", *jobs)
                cluster.wait_idle(timeout=30)
    # slurmd first (no new steps), then the step daemons it left and their jobs, then the rest.
    _kill([p for p, n in cluster.daemons().items() if n == "slurmd"])
    table = list(_processes())
    steps = [
        pid
        for pid, _, argv in table
        if argv and argv[0].startswith("slurmstepd") and _holds(pid, folder)
    ]
    children: dict[int, list[int]] = {}
    for pid, ppid, _ in table:
        children.setdefault(ppid, []).append(pid)
    tree, todo = [], list(steps)
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo.extend(children.get(pid, []))
    if tree and not quiet:
        _say(f"killing {len(tree)} process(es) of job steps left behind")
    _kill(tree, timeout=5)
    _kill(list(cluster.daemons()))
    left = cluster.daemons()
    if left:
        raise ClusterError(f"could not stop {left}; {folder} is kept")
    shutil.rmtree(folder)
    if not quiet:
        _say(f"stopped; removed {folder}")


@contextlib.contextmanager
def running(*, allow_install: bool = False, cpus: int | None = None) -> Iterator[LocalSlurm]:
    """A cluster for the duration of a ``with`` block (stopped and removed at its end)."""
    cluster = start(allow_install=allow_install, cpus=cpus)
    try:
        yield cluster
    finally:
        stop(cluster.folder, quiet=True)


def status(folder: Path) -> str:
    """The daemons, the node and the queue of the cluster in ``folder``, as text."""
    conf = (folder / "slurm.conf").read_text()
    node = next((ln.split()[0][9:] for ln in conf.splitlines() if ln.startswith("NodeName=")), "")
    cluster = LocalSlurm(folder, node, 0)
    daemons = cluster.daemons()
    lines = [f"folder {folder}", f"SLURM_CONF={cluster.conf}"]
    names = sorted(set(daemons.values()))
    lines.append(f"daemons: {', '.join(names) if names else 'none running'}")
    if "slurmctld" in names:
        for cmd in (("sinfo",), ("squeue",)):
            done = cluster.client(*cmd, timeout=30)
            lines.append((done.stdout or done.stderr).rstrip())
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m sabench.cluster.local_slurm",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_start = sub.add_parser("start", help="start a cluster; prints `export SLURM_CONF=...`")
    p_start.add_argument(
        "--install", action="store_true", help=f"install missing packages: {INSTALL_HINT}"
    )
    p_start.add_argument("--cpus", type=int, default=None, help="CPUs (default: every core)")
    for name in ("stop", "status"):
        p = sub.add_parser(name, help=f"{name} a cluster (default: the one of $SLURM_CONF)")
        p.add_argument("folder", type=Path, nargs="?", help="the folder `start` printed")
    args = parser.parse_args(argv)
    try:
        if args.command == "start":
            cluster = start(allow_install=args.install, cpus=args.cpus)
            _say(
                f"one-node cluster up: node {cluster.node}, partition {PARTITION}, "
                f"{cluster.cpus} CPUs, in {cluster.folder}; stop it with "
                "`python -m sabench.cluster.local_slurm stop`"
            )
            for key, value in cluster.env().items():
                print(f"export {key}={value}")
        elif args.command == "stop":
            stop(_folder_of(args.folder))
        else:
            print(status(_folder_of(args.folder)))
    except ClusterError as err:
        _say(f"error: {err}")
        return 2 if args.command == "start" and "not installed" in str(err) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
