"""Non-blocking UDP endpoint shared by both daemons (plant link, GCS links).

Bytes only: no MAVLink knowledge here (framing and validation live in ``geoadapt.mavlink_codec``).
Behaviour, like mavutil's ``udpin`` but explicit:

- binds ``(bind_host, bind_port)`` with SO_REUSEADDR *off*, so a port already in use fails loudly with
  :class:`PortInUseError` naming ``host:port`` (two daemons on one port would silently split traffic);
- :meth:`UdpEndpoint.send` goes to every configured remote and to the most recent ``max_peers`` (8)
  addresses that have sent to us;
- nothing a peer does raises: ICMP port-unreachable (``ConnectionRefusedError``), a full socket
  buffer and other per-datagram ``OSError`` are counted in ``errors`` and the datagram is dropped;
- the receive buffer is 65535 B so no datagram is ever silently truncated; judging sizes (e.g.
  > 2048 B is ``oversized``) is the codec's job.

Linux reports ICMP errors on an *unconnected* UDP socket only with IP_RECVERR; without it a dead peer
is invisible (no error at all). ``report_icmp=True`` turns it on: refusals are then counted (and the
error queue drained) so a daemon can see a dead peer. Either way, a pending error makes the next
``sendto`` fail *without sending*; :meth:`send_to` therefore retries once, so a dead remote never costs
a live one its datagram.
"""

from __future__ import annotations

import collections
import errno
import select
import socket
import sys
import time

__all__ = ["UdpEndpoint", "PortInUseError", "MAX_DATAGRAM", "RECV_BUFSIZE"]

MAX_DATAGRAM = 65507  # largest IPv4 UDP payload
RECV_BUFSIZE = 65535
_IP_RECVERR = 11  # linux/in.h; not exported by the socket module
_IPV6_RECVERR = 25  # linux/in6.h
_MSG_ERRQUEUE = 0x2000  # linux/socket.h
_select = select.select


class PortInUseError(OSError):
    """The UDP address to bind is already taken by another socket."""


def _resolve(host: str, port: int, family: int = 0) -> tuple[int, tuple]:
    """Numeric (family, sockaddr) for host:port, resolved once (sendto with a name resolves per call)."""
    infos = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    if not infos:  # pragma: no cover - getaddrinfo raises instead
        raise OSError(f"cannot resolve {host}:{port}")
    fam, _, _, _, addr = infos[0]
    return fam, addr[:2] if fam == socket.AF_INET else addr


class UdpEndpoint:
    """A bound, non-blocking UDP socket with fixed remotes and a bounded set of learned peers.

    ``remotes``: ``[(host, port), ...]`` always sent to. ``max_peers``: how many distinct senders to
    remember (most recently heard first out last). ``track_peers=False`` disables learning.
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        bind_host: str,
        bind_port: int,
        remotes: list[tuple[str, int]] | tuple = (),
        *,
        max_peers: int = 8,
        track_peers: bool = True,
        report_icmp: bool = False,
        rcvbuf: int | None = None,
    ):
        fam, bind_addr = _resolve(bind_host, int(bind_port))
        self._family = fam
        self.remotes: list[tuple] = [_resolve(h, int(p), fam)[1] for h, p in remotes]
        sock = socket.socket(fam, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
            if rcvbuf:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf))
            self.report_icmp = bool(report_icmp) and sys.platform.startswith("linux")
            if self.report_icmp:
                if fam == socket.AF_INET6:
                    sock.setsockopt(socket.IPPROTO_IPV6, _IPV6_RECVERR, 1)
                else:
                    sock.setsockopt(socket.IPPROTO_IP, _IP_RECVERR, 1)
            try:
                sock.bind(bind_addr)
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    raise PortInUseError(
                        errno.EADDRINUSE, f"UDP {bind_host}:{bind_port} is already in use (another daemon or instance?)"
                    ) from None
                raise OSError(e.errno, f"cannot bind UDP {bind_host}:{bind_port}: {e.strerror}") from None
            sock.setblocking(False)
        except BaseException:
            sock.close()
            raise
        self.sock = sock
        self._fds = (sock.fileno(),)  # for readable(): select() takes a plain fd without a fileno() call
        self.local_addr: tuple = sock.getsockname()
        self.max_peers = int(max_peers)
        self.track_peers = bool(track_peers)
        self._peers: collections.OrderedDict[tuple, None] = collections.OrderedDict()
        self._buf = bytearray(RECV_BUFSIZE)
        self._view = memoryview(self._buf)
        self.errors: collections.Counter = collections.Counter()
        self.last_error: str = ""
        self.tx_datagrams = 0
        self.rx_datagrams = 0

    # ------------------------------------------------------------------ bookkeeping
    @property
    def peers(self) -> list[tuple]:
        """Learned peer addresses, least recently heard first."""
        return list(self._peers)

    def add_peer(self, addr: tuple) -> None:
        """Remember ``addr`` as a peer (most recent); forget the oldest beyond ``max_peers``."""
        peers = self._peers
        if addr in peers:
            peers.move_to_end(addr)
        else:
            peers[addr] = None
            while len(peers) > self.max_peers:
                peers.popitem(last=False)

    def forget_peers(self) -> None:
        self._peers.clear()

    def _count(self, kind: str, detail: str) -> None:
        self.errors[kind] += 1
        self.last_error = f"{kind}: {detail}"

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def closed(self) -> bool:
        return self.sock.fileno() < 0

    # ------------------------------------------------------------------ send
    def send_to(self, data, addr: tuple) -> bool:
        """Send one datagram to ``addr``; True if handed to the kernel. Never raises on network errors."""
        sendto = self.sock.sendto
        for attempt in (0, 1):
            try:
                sendto(data, addr)
                self.tx_datagrams += 1
                return True
            except ConnectionRefusedError:
                # a pending ICMP error from an earlier datagram failed this call without sending: retry once
                self._count("refused", f"ICMP port unreachable pending when sending to {addr}")
            except BlockingIOError:
                self._count("would_block", f"socket send buffer full, dropped datagram to {addr}")
                return False
            except OSError as e:
                if self.closed:
                    raise  # sending on a closed endpoint is a bug, not input
                self._count(errno.errorcode.get(e.errno or 0, "oserror").lower(), f"sendto {addr}: {e.strerror}")
                return False
        return False

    def send(self, data) -> int:
        """Send ``data`` to every remote and learned peer (each address once); return how many took it."""
        ok = 0
        sent: set = set()
        for addr in self.remotes:
            if addr not in sent:
                sent.add(addr)
                ok += self.send_to(data, addr)
        for addr in self._peers:
            if addr not in sent:
                sent.add(addr)
                ok += self.send_to(data, addr)
        return ok

    # ------------------------------------------------------------------ receive
    def _drain_errqueue(self) -> int:
        """Consume queued ICMP errors (IP_RECVERR); return how many."""
        k = 0
        while True:
            try:
                self.sock.recvmsg(1, 1024, _MSG_ERRQUEUE)
            except (BlockingIOError, InterruptedError):
                return k
            except OSError:
                return k
            k += 1
            self._count("refused", "ICMP error queued (peer unreachable)")

    def recv_all(self, max_n: int = 64) -> list[tuple[bytes, tuple]]:
        """Every datagram waiting now (at most ``max_n``), as ``(bytes, addr)``, without blocking."""
        out: list[tuple[bytes, tuple]] = []
        recv_into = self.sock.recvfrom_into
        view = self._view
        refused = 0
        while len(out) < max_n:
            try:
                nbytes, addr = recv_into(self._buf, RECV_BUFSIZE)
            except (BlockingIOError, InterruptedError):
                if self.report_icmp and self._drain_errqueue():
                    continue
                break
            except ConnectionRefusedError:
                refused += 1
                self._count("refused", "ICMP port unreachable reported on receive")
                if refused > max_n:
                    break
                continue
            except OSError as e:
                if self.closed:
                    raise
                self._count(errno.errorcode.get(e.errno or 0, "oserror").lower(), f"recvfrom: {e.strerror}")
                break
            out.append((bytes(view[:nbytes]), addr))
            if self.track_peers:
                self.add_peer(addr)
        self.rx_datagrams += len(out)
        return out

    def recv_one(self) -> tuple[bytes, tuple] | None:
        """The next waiting datagram as ``(bytes, addr)``, or None if there is none: one ``recvfrom`` when a
        datagram is waiting (``recv_all`` needs a second, failing one to learn that the queue is empty), for a
        loop that wants one message and may stop there (the plant's lockstep answer). Errors as ``recv_all``."""
        recv_into = self.sock.recvfrom_into
        for _ in range(64):  # bounded: a run of ICMP refusals cannot hold the caller
            try:
                nbytes, addr = recv_into(self._buf, RECV_BUFSIZE)
            except (BlockingIOError, InterruptedError):
                if self.report_icmp and self._drain_errqueue():
                    continue
                return None
            except ConnectionRefusedError:
                self._count("refused", "ICMP port unreachable reported on receive")
                continue
            except OSError as e:
                if self.closed:
                    raise
                self._count(errno.errorcode.get(e.errno or 0, "oserror").lower(), f"recvfrom: {e.strerror}")
                return None
            self.rx_datagrams += 1
            if self.track_peers:
                self.add_peer(addr)
            return bytes(self._view[:nbytes]), addr
        return None

    def readable(self, timeout_s: float) -> bool:
        """One ``select()`` on the socket, up to ``timeout_s``: True if it is readable, i.e. a datagram *or a
        pending error* is waiting (the receive that follows tells which and counts the error). Cheaper than
        :meth:`wait_readable` (no clock reads, no MSG_PEEK) for a caller that receives right after anyway."""
        try:
            return bool(_select(self._fds, (), (), timeout_s)[0])
        except InterruptedError:  # pragma: no cover - PEP 475 retries select itself
            return False

    def _peek_ready(self) -> bool:
        """Non-blocking: is a datagram waiting? Swallows (and counts) pending ICMP errors."""
        try:
            self.sock.recv(1, socket.MSG_PEEK)
            return True
        except (BlockingIOError, InterruptedError):
            if self.report_icmp:
                self._drain_errqueue()
            return False
        except ConnectionRefusedError:
            self._count("refused", "ICMP port unreachable reported on poll")
            return False
        except OSError as e:
            if self.closed:
                raise
            self._count(errno.errorcode.get(e.errno or 0, "oserror").lower(), f"poll: {e.strerror}")
            return False

    def wait_readable(self, timeout_s: float, spin_s: float = 0.0) -> bool:
        """Wait up to ``timeout_s`` for a datagram; True if one is waiting.

        ``spin_s``: busy-poll with non-blocking peeks for the first ``spin_s`` seconds (lower wake-up
        latency for a lock-step wait, at the cost of a core), then sleep in ``select`` for the rest.
        select() is used rather than poll() because its timeout has microsecond, not millisecond,
        resolution.
        """
        deadline = time.monotonic() + max(0.0, timeout_s)
        if spin_s > 0.0:
            spin_end = min(deadline, time.monotonic() + spin_s)
            while True:
                if self._peek_ready():
                    return True
                if time.monotonic() >= spin_end:
                    break
        while True:
            remaining = deadline - time.monotonic()
            try:
                r, _, _ = select.select((self.sock,), (), (), max(0.0, remaining))
            except InterruptedError:  # pragma: no cover - PEP 475 retries select itself
                r = []
            if r:
                if self._peek_ready():
                    return True
                # readable only because of an error (counted in _peek_ready): keep waiting
            if time.monotonic() >= deadline:
                return False

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        self.sock.close()
        self._fds = (-1,)  # readable() on a closed endpoint raises (ValueError) instead of watching a reused fd

    def __enter__(self) -> "UdpEndpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else f"{self.local_addr[0]}:{self.local_addr[1]}"
        return f"UdpEndpoint({state}, remotes={self.remotes}, peers={len(self._peers)})"
