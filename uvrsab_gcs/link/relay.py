"""A UDP relay between a vehicle and a ground station that loses packets on purpose.

For fault-injection tests and the link benchmark: the vehicle sends to ``vehicle_port`` (its
``udpout://127.0.0.1:PORT``), the relay forwards to the ground station's ``udpin`` port and back,
dropping each datagram with probability ``loss`` (each direction, seeded), or everything once
``cut()`` is called or once ``cut_after_messages`` of a given MAVLink message id have passed
towards the vehicle (a vehicle that disappears in the middle of an upload).
"""

from __future__ import annotations

import random
import select
import socket
import threading


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now (the OS picks it)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
    finally:
        s.close()


def mavlink_message_id(datagram: bytes) -> int | None:
    """The message id of the first MAVLink 1 or 2 packet in ``datagram`` (None if not MAVLink)."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return datagram[7] | (datagram[8] << 8) | (datagram[9] << 16)
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return None


class LossyUdpRelay:
    """Relay vehicle <-> ground station over loopback UDP, dropping a fraction of datagrams."""

    def __init__(self, gcs_port: int, loss: float = 0.0, seed: int = 0, vehicle_port: int | None = None):
        self.gcs_addr = ("127.0.0.1", int(gcs_port))
        self.loss = float(loss)
        self._rng = random.Random(seed)
        self._from_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._from_vehicle.bind(("127.0.0.1", vehicle_port or 0))
        self.vehicle_port = self._from_vehicle.getsockname()[1]
        self._to_gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._to_gcs.bind(("127.0.0.1", 0))
        self._vehicle_addr = None
        self._cut = threading.Event()
        self._stop = threading.Event()
        self.cut_after_messages: tuple[int, int] | None = None  # (message id, count) towards the vehicle
        self._seen_towards_vehicle = 0
        self.passed = [0, 0]  # vehicle->gcs, gcs->vehicle
        self.dropped = [0, 0]
        self._thread = threading.Thread(target=self._run, name="lossy-udp-relay", daemon=True)

    def start(self) -> "LossyUdpRelay":
        self._thread.start()
        return self

    def cut(self) -> None:
        """From now on nothing passes (the vehicle has gone)."""
        self._cut.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._from_vehicle.close()
        self._to_gcs.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def _drop(self, direction: int) -> bool:
        if self._cut.is_set() or (self.loss > 0 and self._rng.random() < self.loss):
            self.dropped[direction] += 1
            return True
        self.passed[direction] += 1
        return False

    def _run(self) -> None:
        socks = [self._from_vehicle, self._to_gcs]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self._from_vehicle:
                    self._vehicle_addr = addr
                    if not self._drop(0):
                        self._to_gcs.sendto(data, self.gcs_addr)
                elif self._vehicle_addr is not None:
                    if self.cut_after_messages is not None:
                        msg_id, count = self.cut_after_messages
                        if mavlink_message_id(data) == msg_id:
                            self._seen_towards_vehicle += 1
                            if self._seen_towards_vehicle > count:
                                self._cut.set()
                    if not self._drop(1):
                        self._from_vehicle.sendto(data, self._vehicle_addr)
