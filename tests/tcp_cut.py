"""A TCP relay whose link can be cut without closing it: a radio out of range.

:class:`CutRelay` listens on a free loopback port and relays every connection to
``target``. :meth:`CutRelay.cut` keeps every connection open but drops every byte from
then on, both ways, as a link that went silent (no FIN, no RST): the peers notice only by
their own lease or keep-alive timeouts. :meth:`CutRelay.restore` forwards again, on the
connections made from then on (a Zenoh client reconnects after its lease). One thread, a
``selectors`` loop; :meth:`CutRelay.close` closes every socket.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading


class CutRelay:
    """Relay TCP from a free port on 127.0.0.1 to ``target``; see the module docstring."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.setblocking(False)
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._listener, selectors.EVENT_READ)
        self._pairs: dict[socket.socket, socket.socket] = {}
        self._dead: set[socket.socket] = set()
        self._open = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cut-relay", daemon=True)
        self._thread.start()

    @property
    def endpoint(self) -> str:
        """The Zenoh endpoint of the relay (``tcp/127.0.0.1:PORT``)."""
        return f"tcp/127.0.0.1:{self._listener.getsockname()[1]}"

    def cut(self) -> None:
        """From now on drop every byte of every open connection (they stay open) and of
        every new one."""
        self._open = False
        self._dead.update(self._pairs)

    def restore(self) -> None:
        """Connections made from now on are relayed again (cut ones stay silent)."""
        self._open = True

    def close(self) -> None:
        """Stop the loop and close every socket."""
        self._stop.set()
        self._thread.join(5.0)
        for sock in [self._listener, *self._pairs]:
            with contextlib.suppress(OSError):
                sock.close()
        self._selector.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self._selector.select(0.05):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                if sock is self._listener:
                    self._accept()
                else:
                    self._pump(sock)

    def _accept(self) -> None:
        with contextlib.suppress(BlockingIOError):
            client, _ = self._listener.accept()
            upstream = socket.create_connection(self.target, timeout=5.0)
            for sock in (client, upstream):  # blocking: sendall never drops a byte
                sock.setblocking(True)
                self._selector.register(sock, selectors.EVENT_READ)
            self._pairs[client] = upstream
            self._pairs[upstream] = client
            if not self._open:
                self._dead.update((client, upstream))

    def _pump(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(65536)  # readable: returns at once
        except OSError:
            data = b""
        peer = self._pairs.get(sock)
        if not data or peer is None:
            self._drop(sock)
            return
        if sock in self._dead:
            return
        with contextlib.suppress(OSError):
            peer.sendall(data)

    def _drop(self, sock: socket.socket) -> None:
        peer = self._pairs.pop(sock, None)
        for s in (sock, peer):
            if s is None:
                continue
            self._pairs.pop(s, None)
            self._dead.discard(s)
            with contextlib.suppress(KeyError, ValueError, OSError):
                self._selector.unregister(s)
            with contextlib.suppress(OSError):
                s.close()
