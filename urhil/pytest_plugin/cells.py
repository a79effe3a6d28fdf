"""The target cell of a HIL test: emulated arms in their own process, real arms, or a mix.

Every arm is reached the same way, by address and the standard UR ports, so a test cannot tell
(and must not care) which kind it talks to; what differs is what the target allows, which the
plugin's markers and ``UrFaults`` enforce.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yaml

from urhil.emulator.control_client import ControlClient, ControlError
from urhil.emulator.faults.spec import NETWORK
from urhil.emulator.process import EmulatorProcess, SubnetLease, start
from urhil.models.cell import DUAL_BASES

ARM_NAMES = ("left", "right")
BASES = {name: list(xyz) for name, xyz in DUAL_BASES.items()}
# Network-level fault kinds: the only ones a fault proxy can put in front of a real arm.
NETWORK_KINDS = NETWORK


@dataclass
class UrArm:
    name: str
    host: str  # where clients connect: the arm, or the fault proxy in front of a real arm
    model: str
    emulated: bool
    upstream: str | None = None  # a real arm's own address while a proxy stands in front of it


@dataclass
class UrCell:
    arms: dict[str, UrArm]
    emulator: EmulatorProcess | None = None
    allow_motion: bool = True
    speed_cap: float = 1.0
    auto_unlock: bool = False  # never on real arms (UR forbids automatic protective-stop reset)
    no_evidence: bool = False  # --ur-no-evidence: no capture, no recording
    _leases: list[SubnetLease] = field(default_factory=list)
    _proxies: dict[str, tuple[subprocess.Popen, ControlClient]] = field(default_factory=dict)
    _faults: UrFaults | None = None
    _tmpdirs: list[Path] = field(default_factory=list)
    workdir: Path | None = None  # emulated cells: where the recording is written while it runs
    evidence_dirs: list[Path] = field(default_factory=list)  # of the tests that failed: close() completes them

    @property
    def emulated(self) -> bool:
        return all(a.emulated for a in self.arms.values())

    @property
    def control(self) -> ControlClient | None:
        """The emulator's control endpoint (motion API, status, physics trace), if any arm is emulated."""
        return self.emulator.control if self.emulator is not None else None

    @property
    def faults(self) -> UrFaults:
        if self._faults is None:
            self._faults = UrFaults(self)
        return self._faults

    # -- real arms: a fault proxy in front ---------------------------------------------------
    def proxy(self, arm: str) -> ControlClient:
        """Put a fault proxy in front of a real arm (once); ``arms[arm].host`` then points at it."""
        if arm in self._proxies:
            return self._proxies[arm][1]
        a = self.arms[arm]
        lease = SubnetLease.acquire()
        self._leases.append(lease)
        listen = lease.host(2)
        evidence: list[str] = []
        if not self.no_evidence:  # the proxy logs the arm side's traffic; dumped on a failure
            self._tmpdirs.append(Path(tempfile.mkdtemp(prefix=f"urhil-proxy-{arm}-")))
            evidence = ["--capture", str(self._tmpdirs[-1])]
        proc = subprocess.Popen([sys.executable, "-m", "urhil.cli", "proxy", "--upstream", a.host,
                                 "--listen", listen, "--name", arm, "--control-port", "0", *evidence],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        url = None
        assert proc.stdout is not None
        said: list[str] = []
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            said.append(line)
            if m := re.match(r"control: (\S+)", line):
                url = m.group(1)
            if line.strip() == "ready" or time.monotonic() > deadline:
                break
        if url is None:
            proc.kill()
            raise RuntimeError(f"fault proxy for {arm} did not start:\n" + "".join(said))
        # Read on what it says: a pipe nobody reads fills up, and a proxy blocked writing its log
        # neither relays nor stops.
        threading.Thread(target=proc.stdout.read, daemon=True).start()
        client = ControlClient(url)
        self._proxies[arm] = (proc, client)
        a.upstream, a.host = a.host, listen
        return client

    # -- evidence ----------------------------------------------------------------------------
    def collect_evidence(self, nodeid: str, base: str | None) -> Path | None:
        """Leave what explains a failure: a pcap per arm, the fault log and the emulator log now,
        the rerun recording when the emulator has stopped (``close``)."""
        if self.emulator is None and not self._proxies:
            return None
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid)[-120:]
        root = Path(base) if base else Path(tempfile.gettempdir()) / "urhil-evidence"
        directory = root / safe
        directory.mkdir(parents=True, exist_ok=True)
        # Real arms: each fault proxy's view of its arm (<arm>.pcap, faults-<arm>.json).
        sources = [(f"faults-{arm}.json", client) for arm, (_, client) in self._proxies.items()]
        if self.emulator is not None:
            sources.append(("faults.json", self.emulator.control))
        for name, control in sources:
            try:
                (directory / name).write_text(json.dumps(control.fault_log(), indent=2))
            except (ControlError, OSError):
                pass
            try:
                control._req("POST", "/capture/dump", {"dir": str(directory)})
            except (ControlError, OSError):
                pass
        if self.emulator is not None:
            (directory / "emulator.log").write_text("".join(self.emulator.lines))
        self.evidence_dirs.append(directory)
        return directory

    def close(self) -> None:
        for proc, _ in self._proxies.values():
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
        if self.emulator is not None:
            self.emulator.stop()  # the emulator writes its recording as it stops
        if self.workdir is not None:
            rrd = self.workdir / "cell.rrd"
            if rrd.exists():
                for directory in self.evidence_dirs:
                    shutil.copy(rrd, directory / "cell.rrd")
            shutil.rmtree(self.workdir, ignore_errors=True)
        for d in self._tmpdirs:
            shutil.rmtree(d, ignore_errors=True)
        for lease in self._leases:
            lease.release()


class UrFaults:
    """Faults for the target: everything on emulated arms; network faults only on real arms."""

    def __init__(self, cell: UrCell) -> None:
        self.cell = cell
        self._added: list[tuple[str, str]] = []  # (where, id)

    def _client_for(self, spec: dict[str, Any]) -> tuple[str, ControlClient]:
        arm = spec.get("arm")
        targets = [self.cell.arms[arm]] if arm in self.cell.arms else list(self.cell.arms.values())
        real = [a for a in targets if not a.emulated]
        if not real:
            assert self.cell.control is not None
            return "emulator", self.cell.control
        if spec.get("kind") not in NETWORK_KINDS:
            pytest.skip(f"{spec.get('kind')} is a safety/controller fault: never injected on real arms")
        if len(real) != 1 or arm is None:
            raise ValueError("on real arms, name one arm per fault (each has its own proxy)")
        return arm, self.cell.proxy(arm)

    def add(self, spec: dict[str, Any] | None = None, **kw: Any) -> str:
        spec = {**(spec or {}), **kw}
        where, client = self._client_for(spec)
        if where != "emulator":
            spec = {**spec, "arm": where}
        fid = client.add_fault(spec)
        self._added.append((where, fid))
        return fid

    def log(self) -> list[dict]:
        out: list[dict] = []
        if self.cell.control is not None:
            out += self.cell.control.fault_log()
        for _, client in self.cell._proxies.values():
            out += client.fault_log()
        return out

    def clear(self) -> None:
        if self.cell.control is not None:
            try:
                self.cell.control.clear_faults()
            except (ControlError, OSError):
                pass
        for _, client in self.cell._proxies.values():
            try:
                client.clear_faults()
            except (ControlError, OSError):
                pass
        self._added.clear()


def _real_arms(config: pytest.Config) -> dict[str, dict[str, Any]]:
    """{name: {"host": ..., "model": ...}} of the real arms the options name."""
    real: dict[str, dict[str, Any]] = {}
    cell_file = config.getoption("--ur-cell")
    if cell_file:
        data = yaml.safe_load(Path(cell_file).read_text()) or {}
        for a in data.get("arms", []):
            if a.get("emulated"):
                continue
            real[a["name"]] = {"host": a["host"], "model": a.get("model", data.get("model", "ur10e"))}
    for name in ARM_NAMES:
        host = config.getoption(f"--ur-{name}")
        if host:
            real[name] = {"host": host, "model": config.getoption("--ur-model")}
    return real


def open_cell(config: pytest.Config) -> UrCell:
    model = config.getoption("--ur-model")
    real = _real_arms(config)
    arms: dict[str, UrArm] = {}
    for name, a in real.items():
        arms[name] = UrArm(name, a["host"], a["model"], emulated=False)
    missing = [n for n in ARM_NAMES if n not in arms]
    cell = UrCell(arms=arms, no_evidence=bool(config.getoption("--ur-no-evidence")))
    if missing:
        lease = SubnetLease.acquire()
        cell._leases.append(lease)
        spec = {"model": model, "arms": [
            {"name": n, "host": lease.host(2 + i), "base_xyz": BASES[n]} for i, n in enumerate(missing)]}
        work = Path(tempfile.mkdtemp(prefix="urhil-cell-"))
        cell.workdir = work
        path = work / "cell.yaml"
        path.write_text(yaml.safe_dump(spec))
        evidence = ([] if cell.no_evidence
                    else ["--capture", str(work), "--record", str(work / "cell.rrd")])
        cell.emulator = start("--config", str(path), *evidence)
        for n in missing:
            arms[n] = UrArm(n, cell.emulator.endpoints[n], model, emulated=True)
    if real:
        cell.allow_motion = bool(config.getoption("--ur-allow-motion"))
        cell.speed_cap = float(config.getoption("--ur-speed-cap"))
    else:
        cell.auto_unlock = True  # an emulated cell may unlock protective stops by itself
    cell.arms = {n: arms[n] for n in ARM_NAMES if n in arms}
    return cell
