"""Two emulated hosts on one Linux machine: network namespaces joined by a veth pair.

The bench splits over two PCs (the bench PC with the ADCS/hexapod bridge, the gyro driver and
the recorder; the terminal PC with the calibrator, propagator and commander). Here each PC is
a network namespace of its own with only ``lo`` and one end of a veth pair, addressed from a
private /24 chosen by the caller (default 10.77.0.1 and .2). Nothing is bridged to the host's
interfaces, so nothing a process inside can send reaches them. To make the wire as quiet as a
cable between two PCs that know each other's address:

- IPv6 is disabled in both namespaces before the links come up (no router solicitations, no
  MLD reports: the kernel's own multicast);
- ARP is off on the veth and each end has the other's MAC as a permanent neighbour (no ARP
  broadcast);

so every frame on the veth is unicast IPv4 between the two addresses. :class:`Capture` runs
``tcpdump`` inside a namespace and :func:`summarise_capture` reads the file back with
``tcpdump -r`` to prove it. Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN), ``ip`` (iproute2) and
``tcpdump``; :func:`unavailable_reason` says what is missing. No ROS import here.
"""
from __future__ import annotations

import ipaddress
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import time

from lct_ff.bench.proc import stop, stop_all
from lct_ff.errors import LctFfError

#: every namespace and veth this module makes starts with this (so leftovers can be found)
PREFIX = 'lctff'


def _run(cmd: list[str], timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except FileNotFoundError:
        raise LctFfError(f'{cmd[0]} is not installed (apt-get install iproute2 tcpdump)') \
            from None
    except subprocess.TimeoutExpired:
        raise LctFfError(f'{" ".join(cmd)} did not finish within {timeout_s:g} s') from None
    if res.returncode != 0:
        raise LctFfError(f'{" ".join(cmd)} failed ({res.returncode}): '
                         f'{(res.stderr or res.stdout).strip()}')
    return res


def unavailable_reason() -> str | None:
    """Why two namespaces cannot be made here (None: they can).

    Checks the tools, then really creates and deletes a probe namespace (a container without
    CAP_SYS_ADMIN has ``ip`` but cannot use it).
    """
    for tool in ('ip', 'tcpdump'):
        if shutil.which(tool) is None:
            return (f'{tool} is not installed (Debian: apt-get install iproute2 tcpdump; '
                    'scripts/setup.sh does it when run as root)')
    if os.geteuid() != 0:
        return 'network namespaces need root (CAP_SYS_ADMIN, CAP_NET_ADMIN)'
    probe = f'{PREFIX}probe{os.getpid()}'
    res = subprocess.run(['ip', 'netns', 'add', probe], capture_output=True, text=True)
    if res.returncode != 0:
        return f'cannot create a network namespace: {res.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)
    return None


def remove_stale() -> list[str]:
    """Delete namespaces of this module whose creating process is gone; return their names.

    A run killed before its clean-up leaves its namespaces (and their veth ends) behind; the
    creator's pid is the numeric tail of the name.
    """
    res = subprocess.run(['ip', '-j', 'netns', 'list'], capture_output=True, text=True)
    if res.returncode != 0 or not res.stdout.strip():
        return []
    removed = []
    for entry in json.loads(res.stdout):
        m = re.fullmatch(rf'{PREFIX}(\d+)[a-z]', entry.get('name', ''))
        if m and not Path(f'/proc/{m.group(1)}').exists():
            subprocess.run(['ip', 'netns', 'del', entry['name']], capture_output=True)
            removed.append(entry['name'])
    return removed


class HostPair:
    """Two network namespaces ("hosts") joined by a veth pair; deleted on exit, always.

    Parameters
    ----------
    names : tuple of str
        Role names of the two hosts (e.g. ``('bench', 'terminal')``); the namespaces are
        ``lctff<pid>a`` and ``lctff<pid>b``.
    subnet : str
        An IPv4 /24 (or smaller) network for the veth; the hosts get its first two addresses.

    Use as a context manager. :meth:`close` (also run on exit, on an exception and by the
    context manager) ends every process started through :meth:`popen` and deletes both
    namespaces, which removes the veth pair with them.
    """

    def __init__(self, names=('bench', 'terminal'), subnet: str = '10.77.0.0/24'):
        net = ipaddress.ip_network(subnet, strict=True)
        if net.version != 4 or net.num_addresses < 4:
            raise LctFfError(f'subnet {subnet!r}: expected an IPv4 network of at least 4 '
                             'addresses, e.g. 10.77.0.0/24')
        if not net.is_private:
            raise LctFfError(f'subnet {subnet!r} is not a private range: choose one such as '
                             '10.77.0.0/24 that no real network of this machine uses')
        if len(names) != 2 or names[0] == names[1]:
            raise LctFfError(f'names {names!r}: expected two different role names')
        self.roles = tuple(names)
        self.prefixlen = net.prefixlen
        hosts = list(net.hosts())[:2]
        tag = f'{PREFIX}{os.getpid()}'
        self.ns = {names[0]: f'{tag}a', names[1]: f'{tag}b'}
        self.ifname = {names[0]: f'{PREFIX}{os.getpid() % 100000}a',
                       names[1]: f'{PREFIX}{os.getpid() % 100000}b'}
        self.addr = {names[0]: str(hosts[0]), names[1]: str(hosts[1])}
        self.subnet = str(net)
        self._procs: list[subprocess.Popen] = []
        self._up = False

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> HostPair:
        try:
            self.create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def create(self) -> None:
        a, b = self.roles
        self._up = True
        for role in self.roles:
            _run(['ip', 'netns', 'add', self.ns[role]])
            # no IPv6 at all: the kernel would send router solicitations and MLD (multicast)
            self._disable_ipv6(role, ('all', 'default'))
            self.ip(role, 'link', 'set', 'lo', 'up')
        _run(['ip', 'link', 'add', self.ifname[a], 'netns', self.ns[a], 'type', 'veth',
              'peer', 'name', self.ifname[b], 'netns', self.ns[b]])
        mac = {}
        for role in self.roles:
            dev = self.ifname[role]
            self._disable_ipv6(role, (dev,))
            self.ip(role, 'link', 'set', 'dev', dev, 'arp', 'off')
            self.ip(role, 'addr', 'add', f'{self.addr[role]}/{self.prefixlen}', 'dev', dev)
            info = json.loads(self.ip(role, '-j', 'link', 'show', 'dev', dev).stdout)
            mac[role] = info[0]['address']
        for role, other in ((a, b), (b, a)):
            dev = self.ifname[role]
            self.ip(role, 'neigh', 'replace', self.addr[other], 'lladdr', mac[other], 'dev', dev,
                    'nud', 'permanent')
            self.ip(role, 'link', 'set', 'dev', dev, 'up')
        self.mac = mac
        # a participant lists the interfaces it can use when it is created: the link must be
        # up (carrier on both ends) before any node starts
        deadline = time.monotonic() + 30.0
        while not all(self.link_state(role) == 'UP' for role in self.roles):
            if time.monotonic() > deadline:
                raise LctFfError(f'the veth pair did not come up within 30 s: '
                                 f'{ {r: self.link_state(r) for r in self.roles} }')
            time.sleep(0.05)

    def link_state(self, role: str) -> str:
        """Operational state of ``role``'s veth end (``UP`` once both ends are up)."""
        info = json.loads(self.ip(role, '-j', 'link', 'show', 'dev', self.ifname[role]).stdout)
        return str(info[0].get('operstate', 'UNKNOWN'))

    def _disable_ipv6(self, role: str, keys) -> None:
        # /proc/sys/net belongs to the namespace of the writer; no sysctl binary needed (a
        # minimal Debian has none); a kernel without IPv6 has no such files
        paths = ' '.join(f'/proc/sys/net/ipv6/conf/{k}/disable_ipv6' for k in keys)
        self.run(role, ['sh', '-c', f'for f in {paths}; do [ ! -e "$f" ] || echo 1 > "$f"; '
                                    'done'])

    def interfaces(self, role: str) -> list[str]:
        """Names of every interface of ``role``'s host (``lo`` and its veth end only)."""
        return sorted(e['ifname'] for e in json.loads(self.ip(role, '-j', 'link', 'show').stdout))

    def close(self) -> None:
        """Stop the processes started here (SIGINT, then SIGKILL), delete both namespaces."""
        stop_all(self._procs)
        self._procs.clear()
        if self._up:
            for role in self.roles:
                subprocess.run(['ip', 'netns', 'del', self.ns[role]], capture_output=True)
            self._up = False

    def exists(self) -> dict[str, bool]:
        """Whether each namespace exists (for tests of the clean-up)."""
        return {role: Path('/run/netns', ns).exists() for role, ns in self.ns.items()}

    # ------------------------------------------------------------------ processes
    def exec_prefix(self, role: str) -> list[str]:
        """The command prefix that runs a program on ``role``'s host."""
        return ['ip', 'netns', 'exec', self.ns[role]]

    def run(self, role: str, cmd: list[str], timeout_s: float = 60.0):
        """Run ``cmd`` on ``role``'s host and wait for it (LctFfError if it fails)."""
        return _run(self.exec_prefix(role) + list(cmd), timeout_s)

    def ip(self, role: str, *args: str):
        """``ip -n <namespace> args...`` (no exec into the namespace needed)."""
        return _run(['ip', '-n', self.ns[role], *args])

    def popen(self, role: str, cmd: list[str], **kwargs) -> subprocess.Popen:
        """Start ``cmd`` on ``role``'s host; it is ended by :meth:`close` if still running."""
        p = subprocess.Popen(self.exec_prefix(role) + list(cmd), **kwargs)
        self._procs.append(p)
        return p

    def ifindex(self, role: str) -> int:
        """Interface index of ``role``'s veth end inside its namespace."""
        info = json.loads(self.ip(role, '-j', 'link', 'show', 'dev', self.ifname[role]).stdout)
        return int(info[0]['ifindex'])

    def peer_of(self, role: str) -> str:
        return self.addr[self.roles[1] if role == self.roles[0] else self.roles[0]]

    def ros_env(self, role: str, base: dict, domain_id: int) -> dict:
        """``base`` with the discovery settings of ``role``'s host: LOCALHOST automatic
        discovery plus the other host as the one static peer, and the domain id."""
        env = dict(base)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['ROS_STATIC_PEERS'] = self.peer_of(role)
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
        env.pop('ROS_LOCALHOST_ONLY', None)   # deprecated; it would override both
        return env


class Capture:
    """``tcpdump`` on every interface of one host (or of the machine's own namespace).

    Parameters
    ----------
    path : Path
        The pcap file to write.
    pair, role : HostPair and role name, optional
        Capture inside that host's namespace; without them, in the namespace of this process
        (the machine's own interfaces).
    bpf : str
        A capture filter (tcpdump syntax); empty: every packet.
    """

    def __init__(self, path: Path, pair: HostPair | None = None, role: str | None = None,
                 bpf: str = ''):
        self.path = Path(path)
        self.pair, self.role, self.bpf = pair, role, bpf
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> Capture:
        cmd = ['tcpdump', '-i', 'any', '-nn', '-U', '-w', str(self.path)]
        cmd += self.bpf.split() if self.bpf else []
        prefix = self.pair.exec_prefix(self.role) if self.pair is not None else []
        self.proc = subprocess.Popen(prefix + cmd, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        # tcpdump says "listening on any" once the socket is open: nothing sent after is missed
        # (after a line naming the link type); EOF first means it failed
        said = []
        while not said or 'listening on' not in said[-1]:
            line = self.proc.stderr.readline()
            if not line:
                self.proc.wait()
                raise LctFfError(f'tcpdump did not start: {" ".join(said).strip()}')
            said.append(line.strip())
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            stop(self.proc)
            self.proc.stderr.close()


#: one packet of ``tcpdump -r FILE -nn -e -tt -v`` on a Linux "any" capture (SLL2):
#: "<t> <if> <In|Out|M|B|P> ifindex <n> <mac> ethertype <type> (<hex>), length <n>: <rest>"
_LINE = re.compile(r'^(?P<t>\d+\.\d+)\s+(?P<ifname>\S+)\s+(?P<dir>In|Out|M|B|P)\s+'
                   r'ifindex\s+(?P<ifindex>\d+)\s+(?P<mac>\S+)\s+ethertype\s+(?P<etype>\S+)'
                   r'\s+\(0x[0-9a-f]+\),\s+length\s+\d+:\s+(?P<rest>.*)$')
_IPV4 = re.compile(r'(?P<src>\d+\.\d+\.\d+\.\d+)(?:\.(?P<sport>\d+))? > '
                   r'(?P<dst>\d+\.\d+\.\d+\.\d+)(?:\.(?P<dport>\d+))?:')


def _read(path: Path, args: list[str]) -> list[str]:
    res = subprocess.run(['tcpdump', '-r', str(path), '-nn', *args], capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise LctFfError(f'tcpdump -r {path} failed: {res.stderr.strip()}')
    return [ln for ln in res.stdout.splitlines() if ln.strip()]


def summarise_capture(path: Path, allowed: set[str], veth_ifindex: int | None = None) -> dict:
    """Read a capture back with ``tcpdump -r`` and classify every packet.

    Returns counts: ``packets``; ``multicast`` (link-layer multicast or an IPv4 destination
    in 224.0.0.0/4); ``broadcast``; ``not_ipv4`` (IPv6, ARP, anything else) with the
    ethertypes seen; ``foreign`` (an IPv4 address outside ``allowed``); ``veth_unicast``
    (unicast IPv4 between allowed addresses on the interface ``veth_ifindex``); ``loopback``
    (127.0.0.0/8 on both ends); by content ``rtps``, ``icmp_port_unreachable`` (answers
    to discovery probes of unused participant ports), ``ip_fragments`` and ``other``
    (anything else); and up to 10 example lines of anything unexpected.
    """
    lines = _read(path, ['-e', '-tt'])
    out = {'packets': 0, 'multicast': 0, 'broadcast': 0, 'not_ipv4': 0, 'ethertypes': {},
           'foreign': 0, 'veth_unicast': 0, 'loopback': 0, 'other_interface': 0,
           'unparsed': 0, 'examples': []}

    def odd(line):
        if len(out['examples']) < 10:
            out['examples'].append(line)

    for line in lines:
        out['packets'] += 1
        m = _LINE.match(line)
        if not m:
            out['unparsed'] += 1
            odd(line)
            continue
        etype = m['etype']
        out['ethertypes'][etype] = out['ethertypes'].get(etype, 0) + 1
        if m['dir'] == 'M':
            out['multicast'] += 1
            odd(line)
        elif m['dir'] == 'B':
            out['broadcast'] += 1
            odd(line)
        if etype != 'IPv4':
            out['not_ipv4'] += 1
            odd(line)
            continue
        ip = _IPV4.search(m['rest'])
        if not ip:
            out['unparsed'] += 1
            odd(line)
            continue
        src, dst = ipaddress.ip_address(ip['src']), ipaddress.ip_address(ip['dst'])
        if dst.is_multicast or str(dst) == '255.255.255.255':
            out['multicast'] += 1
            odd(line)
        if src.is_loopback and dst.is_loopback:
            out['loopback'] += 1
            continue
        if ip['src'] not in allowed or ip['dst'] not in allowed:
            out['foreign'] += 1
            odd(line)
            continue
        if veth_ifindex is not None and int(m['ifindex']) != veth_ifindex:
            out['other_interface'] += 1
            odd(line)
            continue
        out['veth_unicast'] += 1
    # by content (tcpdump has no RTPS dissector and names some ports after other protocols):
    # RTPS is UDP whose payload starts with the magic "RTPS"; discovery also probes the
    # participant ports of its peers, and a probe to a port nobody holds is answered by an
    # ICMP port unreachable; a datagram larger than the MTU (a participant announcement)
    # travels as IP fragments whose later parts carry no UDP header
    classes = {'rtps': 'udp and udp[8:4] = 0x52545053',
               'icmp_port_unreachable': 'icmp[icmptype] = icmp-unreach and icmp[icmpcode] = 3',
               'ip_fragments': 'ip and (ip[6:2] & 0x1fff) != 0'}
    for key, bpf in classes.items():
        out[key] = len(_read(path, ['-q', bpf]))
    other = _read(path, ['-q', 'not ((' + ') or ('.join(classes.values()) + '))'])
    out['other'] = len(other)
    out['examples'] += other[:max(0, 10 - len(out['examples']))]
    return out
