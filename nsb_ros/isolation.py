"""What keeps a launched graph to itself: a ROS domain of its own, DDS on loopback only, and the
Fast DDS shared-memory files of a killed node removed. No ROS import (the launcher's side).

Domain ids. A launch holds an exclusive ``flock`` on ``LOCK_DIR/<id>.lock`` for as long as any
process of its graph lives: the nodes inherit the locked descriptor, and the kernel drops the lock
when the last holder exits, also after ``kill -9``, so a stale lock file never blocks anything. A
domain also counts as busy when some process (a ROS 2 program outside this project, a graph of a
test) has a UDP socket on one of its RTPS ports (``DOMAIN_PORT_BASE`` + ``DOMAIN_PORT_GAIN`` *
id ..., read from /proc/net/udp{,6}). Without a requested id the first free one of
``AUTO_DOMAINS`` is taken.

Loopback. ``write_loopback_profile`` writes the Fast DDS XML profile the graph's processes load
(FASTRTPS_/FASTDDS_DEFAULT_PROFILES_FILE): a UDPv4 transport whitelisted to 127.0.0.1 plus shared
memory, no built-in transports, unicast discovery to the loopback ports of the domain's first
``INITIAL_PEERS`` participants, no multicast. rmw_fastrtps' own ``LOCALHOST`` discovery range
must not be combined with it: that adds a UDP transport of its own with sockets on 0.0.0.0 and
the external address (seen with rmw_fastrtps_cpp 8.4.3), so the graph runs with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` and the profile decides.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
from dataclasses import dataclass
from pathlib import Path

LOCK_DIR = Path(os.environ.get("NSB_TRANSPORT_DOMAIN_LOCK_DIR", "/tmp/nsb_transport-ros-domains"))
# Ids whose RTPS ports stay below Linux's ephemeral range (32768); 0, every ROS tool's default, is
# left to them.
AUTO_DOMAINS = range(1, 102)
MAX_DOMAIN_ID = 232  # the largest id whose ports fit in 16 bits (RTPS port mapping)
DOMAIN_PORT_BASE = 7400  # RTPS PB
DOMAIN_PORT_GAIN = 250  # RTPS DG: ports per domain
PARTICIPANT_PORT_GAIN = 2  # RTPS PG
METATRAFFIC_UNICAST_OFFSET = 10  # RTPS d1
INITIAL_PEERS = 32  # participants of one domain on this machine that discovery reaches
SHM_DIR = Path("/dev/shm")


class DomainBusyError(ValueError):
    """The requested ROS domain id is in use on this machine."""


def domain_ports(domain_id: int) -> range:
    """The UDP ports RTPS uses for ``domain_id`` (discovery and user traffic of every
    participant)."""
    start = DOMAIN_PORT_BASE + DOMAIN_PORT_GAIN * domain_id
    return range(start, start + DOMAIN_PORT_GAIN)


def bound_udp_ports() -> set[int]:
    """Local ports of every UDP socket of this network namespace."""
    ports = set()
    for name in ("udp", "udp6"):
        try:
            lines = Path("/proc/net", name).read_text().splitlines()[1:]
        except OSError:
            continue
        ports.update(int(line.split()[1].rsplit(":", 1)[1], 16) for line in lines)
    return ports


@dataclass
class DomainLock:
    """An acquired domain id and the locked descriptor (inheritable: pass it to the graph's
    processes so the lock lives as long as the last of them)."""

    domain_id: int
    fd: int

    def release(self) -> None:
        """Close this process's descriptor (the lock ends once no child holds it either)."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _open_lock(path: Path) -> int:
    """A descriptor of the lock file ``path``, made (with its directory) usable by every user of
    the machine: the domains are the machine's."""
    try:
        path.parent.mkdir(parents=True)
        path.parent.chmod(0o1777)  # sticky, as /tmp: anyone adds lock files, none removes others'
    except FileExistsError:
        pass
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
        os.fchmod(fd, 0o666)  # past the umask
        return fd
    except FileExistsError:
        pass
    try:
        return os.open(path, os.O_RDWR)
    except PermissionError:  # another user's file made before it was opened to all: flock still works
        return os.open(path, os.O_RDONLY)


def _try_lock(domain_id: int) -> tuple[DomainLock | None, str]:
    """The lock of ``domain_id``, or None and why it is busy."""
    path = LOCK_DIR / f"{domain_id}.lock"
    fd = _open_lock(path)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        return None, f"another nsb-transport launch (pid {holder}) holds {path}"
    ports = domain_ports(domain_id)
    if not bound_udp_ports().isdisjoint(ports):
        os.close(fd)
        return None, f"UDP ports of its range {ports.start}..{ports.stop - 1} are bound by other processes"
    with contextlib.suppress(OSError):  # read-only: the holder's pid is just not named
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    os.set_inheritable(fd, True)
    return DomainLock(domain_id, fd), ""


def acquire_domain(requested: int | None) -> DomainLock:
    """Lock ``requested`` (DomainBusyError if it is in use, ValueError if out of range) or, for
    None, the first free id of AUTO_DOMAINS."""
    if requested is not None:
        if not 0 <= requested <= MAX_DOMAIN_ID:
            raise ValueError(f"--domain-id must be in 0..{MAX_DOMAIN_ID}, got {requested}")
        lock, why = _try_lock(requested)
        if lock is None:
            raise DomainBusyError(
                f"ROS domain {requested} is in use: {why}; choose another --domain-id, or leave it out "
                "to get a free one"
            )
        return lock
    for domain_id in AUTO_DOMAINS:
        lock, _ = _try_lock(domain_id)
        if lock is not None:
            return lock
    raise DomainBusyError(f"no free ROS domain id in {AUTO_DOMAINS.start}..{AUTO_DOMAINS.stop - 1}")


def _locator(address: str, port: int | None = None) -> str:
    port_xml = "" if port is None else f"<port>{port}</port>"
    return f"<locator><udpv4><address>{address}</address>{port_xml}</udpv4></locator>"


def write_loopback_profile(path: Path, domain_id: int) -> Path:
    """Write the loopback-only Fast DDS profile for ``domain_id`` to ``path``; returns it."""
    first = DOMAIN_PORT_BASE + DOMAIN_PORT_GAIN * domain_id + METATRAFFIC_UNICAST_OFFSET
    peers = "\n".join(
        f"            {_locator('127.0.0.1', first + PARTICIPANT_PORT_GAIN * k)}"
        for k in range(INITIAL_PEERS)
    )
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- Written by nsb-transport launch: DDS on loopback (UDPv4 127.0.0.1) and shared memory only. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="nsb_transport_loopback" is_default_profile="true">
      <rtps>
        <builtin>
          <metatrafficUnicastLocatorList>{_locator("127.0.0.1")}</metatrafficUnicastLocatorList>
          <initialPeersList>
{peers}
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>{_locator("127.0.0.1")}</defaultUnicastLocatorList>
        <userTransports>
          <transport_id>udp_loopback</transport_id>
          <transport_id>shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
""")
    return path


# Fast DDS names its shared-memory segments fastrtps_<16 hex> and its ports fastrtps_port<N>; the
# owner holds an flock on <name>_el while it lives.
_SHM_LOCK = re.compile(r"^(fastrtps_(?:[0-9a-f]{16}|port\d+))_el$")


def shm_locks_of(pid: int) -> set[str]:
    """Names of the Fast DDS segments process ``pid`` owns (the ``_el`` files it holds open)."""
    names = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return names
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        match = _SHM_LOCK.match(os.path.basename(target)) if target.startswith(str(SHM_DIR)) else None
        if match:
            names.add(match.group(1))
    return names


def remove_dead_segments(names: set[str]) -> list[str]:
    """Remove the segments ``names`` whose owner is gone (nobody holds their ``_el`` lock): the
    segment, its lock files and its port mutex. Returns the files removed."""
    removed = []
    for name in sorted(names):
        lock = SHM_DIR / f"{name}_el"
        try:
            fd = os.open(lock, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            continue  # alive: a new owner (or the owner) holds it
        finally:
            os.close(fd)
        for path in (SHM_DIR / name, lock, SHM_DIR / f"{name}_sl", SHM_DIR / f"sem.{name}_mutex"):
            try:
                path.unlink()
                removed.append(path.name)
            except FileNotFoundError:
                pass
    return removed
