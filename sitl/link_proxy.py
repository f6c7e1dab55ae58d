"""A TCP proxy between a drone's Zenoh session and the ground station's router, which can
cut the link for a while (the ``link`` fault): open connections are closed and new ones
refused until the window ends; then the session reconnects by itself."""

from __future__ import annotations

import socket
import threading
import time


class LinkProxy:
    def __init__(self, target: tuple[str, int], cuts: list[tuple[float, float]] | None = None) -> None:
        self.target, self.cuts = target, cuts or []  # cuts: (start UNIX s, end UNIX s)
        self.server = socket.socket()
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(16)
        self.server.settimeout(0.2)
        self.port = self.server.getsockname()[1]
        self._conns: list[socket.socket] = []
        self._stop = threading.Event()
        self.refused = 0
        threading.Thread(target=self._accept, daemon=True).start()
        threading.Thread(target=self._cutter, daemon=True).start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def cut(self) -> bool:
        now = time.time()
        return any(start <= now < end for start, end in self.cuts)

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except (socket.timeout, OSError):
                continue
            if self.cut():
                self.refused += 1
                client.close()
                continue
            try:
                upstream = socket.create_connection(self.target, timeout=2)
            except OSError:
                client.close()
                continue
            self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            try:
                s.close()
            except OSError:
                pass

    def _cutter(self) -> None:
        while not self._stop.is_set():
            if self.cut() and self._conns:
                for s in self._conns:
                    try:
                        s.shutdown(socket.SHUT_RDWR)
                        s.close()
                    except OSError:
                        pass
                self._conns = []
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self.server.close()
        for s in self._conns:
            try:
                s.close()
            except OSError:
                pass
