"""A FAKE Robotiq URCap gripper socket (the ASCII SET/GET protocol of port 63352) on 127.0.0.1.

No gripper exists on these machines. The fake answers ``ack`` to SET (several variables per line), ``VAR n`` to
GET; activation (ACT 1) takes ``activation_s`` to reach STA 3; with GTO 1 the finger register POS moves toward
the requested one at a rate set by SPE and stops at ``object_position`` when one is placed (OBJ 2).
"""

from __future__ import annotations

import socket
import threading
import time


class FakeUrcap:
    def __init__(self, activation_s: float = 0.2, answer: bool = True) -> None:
        self.regs = {"ACT": 0, "GTO": 0, "STA": 0, "POS": 0, "PRE": 0, "SPE": 255, "FOR": 0, "OBJ": 0, "FLT": 0}
        self.activation_s = activation_s
        self.answer = answer  # False: accept and read but never reply (a hung controller)
        self.object_position: int | None = None
        self.lines: list[str] = []
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.lock = threading.Lock()
        self.clients: list[socket.socket] = []
        self._stop = threading.Event()
        self._activated_at: float | None = None
        self._pos = 0.0
        threading.Thread(target=self._accept, daemon=True).start()
        threading.Thread(target=self._physics, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            self.clients.append(client)
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        buffer = b""
        while not self._stop.is_set():
            try:
                data = client.recv(1024)
            except OSError:
                return
            if not data:
                return
            buffer += data
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                reply = self._handle(raw.decode().strip())
                if self.answer:
                    try:
                        client.sendall(reply.encode())
                    except OSError:
                        return

    def _handle(self, line: str) -> str:
        with self.lock:
            self.lines.append(line)
            words = line.split()
            if len(words) >= 3 and words[0] == "SET" and len(words) % 2 == 1:
                for name, value in zip(words[1::2], words[2::2], strict=True):
                    value = int(value)
                    if name == "POS":
                        self.regs["PRE"] = value
                        self.regs["OBJ"] = 0
                    else:
                        self.regs[name] = value
                    if name == "ACT" and value == 1:
                        self._activated_at = time.monotonic()
                        self.regs["STA"] = 1
                return "ack"
            if len(words) == 2 and words[0] == "GET" and words[1] in self.regs:
                return f"{words[1]} {self.regs[words[1]]}"
            return "?"

    def _physics(self) -> None:
        while not self._stop.is_set():
            time.sleep(0.01)
            with self.lock:
                if self._activated_at is not None and time.monotonic() - self._activated_at > self.activation_s:
                    self.regs["STA"] = 3
                if self.regs["STA"] != 3 or not self.regs["GTO"]:
                    continue
                target = self.regs["PRE"]
                if self.object_position is not None and target > self.object_position:
                    target = self.object_position  # fingers stop on the object while closing
                step = 2.0 + self.regs["SPE"] / 255.0 * 20.0  # registers per 10 ms
                delta = target - self._pos
                self._pos = target if abs(delta) <= step else self._pos + step * (1 if delta > 0 else -1)
                self.regs["POS"] = int(round(self._pos))
                if self._pos == target:
                    self.regs["OBJ"] = 2 if target != self.regs["PRE"] else 3

    def drop(self) -> None:
        """The controller goes away: every connection closed, no new ones accepted."""
        self._stop.set()
        try:
            self.server.shutdown(socket.SHUT_RDWR)  # wakes the accept() (close alone leaves it listening)
        except OSError:
            pass
        self.server.close()
        for client in self.clients:
            try:
                client.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            client.close()

    def close(self) -> None:
        self.drop()
