"""The ``natnet`` mocap source: OptiTrack Motive's NatNet stream (UDP): one rigid body's pose,
stamped with its capture time from the frame's own timing fields.

The layouts are those of the NatNet SDK's direct-depacketization samples (PacketClient,
NatNetClient.py) and NatNetTypes.h, little endian, NatNet 3.0 and later (Motive 2.0 on; older
streams carry no frame timestamps and are refused). Every datagram is uint16 message id, uint16
payload bytes, payload.

- ``start`` asks Motive's command port (1510) with NAT_CONNECT (id 0; 273 zero bytes: an
  anonymous sSender of 264, sConnectionOptions of 5, 4 spare) and reads the NAT_SERVERINFO
  answer (id 1, sSender_Server, packed): char[256] application name, uint8[4] its version,
  uint8[4] the NatNet version of the stream, uint64 ``HighResClockFrequency`` (ticks per second
  of the host clock that stamps the frames), uint16 data port, bool multicast, uint8[4] the
  multicast group (joined when multicast). No answer, a stream older than 3.0 or no clock
  frequency is one error line.
- A frame of data (id 7): int32 frame number, then sections, each an int32 count followed (from
  NatNet 4.1) by an int32 byte size of the section: marker sets (NUL-terminated name, int32 n,
  n x 3 float32), legacy unlabeled markers (3 float32 each), rigid bodies (int32 id, position
  3 float32 [m], orientation qx qy qz qw float32, mean marker error float32, int16 params with
  bit 0 "tracking valid": 38 bytes), skeletons (int32 id, int32 n, n rigid bodies), assets (4.1
  on), labeled markers (int32 id, 3 float32, float32 size, int16 params, float32 residual: 26
  bytes), force plates and devices (int32 id, int32 channels, per channel int32 n and n
  float32). Then the suffix: uint32 timecode, uint32 timecode sub-frame, float64 timestamp (s
  since Motive started), uint64 camera mid-exposure, uint64 camera data received, uint64
  transmit (ticks of the host clock), from 4.1 optionally uint32 precision timestamp seconds and
  fraction, int16 params (bit 0 recording, bit 1 tracked models changed), int32 end of data (0).
  On 4.1+ the sections after the rigid bodies are stepped over by their byte size; a frame whose
  walk does not end exactly at the payload's end (another bitstream version than the server
  said) is dropped and counted.

Timing, as the SDK defines it (tick differences / ``HighResClockFrequency``): *software latency*
= transmit - data received (Motive's processing), *system latency* = transmit - mid-exposure
(from the middle of the camera exposure to the send; a zero mid-exposure stamp means not
measured: USB cameras, playback, and then the software latency is what is known). The pose is
stamped with its capture time on the deploy clock: arrival - system latency (software latency
where that is all there is). The network transit after the transmit stamp is not known without a
clock sync and is not subtracted (well under a millisecond on a lab network). Every frame's
timing is kept for the log (``log_rows``: ``/mocap/natnet``, one row per frame received).
"""

from __future__ import annotations

import socket
import struct
import threading
from dataclasses import dataclass

import numpy as np

from stages.common.errors import InputError

from .backend import ObjectPose

NAT_CONNECT, NAT_SERVERINFO, NAT_FRAMEOFDATA = 0, 1, 7
SENDER_BYTES = 256 + 4 + 4  # sSender
SERVER_INFO_BYTES = SENDER_BYTES + 8 + 2 + 1 + 4  # sSender_Server
CONNECT_PAYLOAD_BYTES = SENDER_BYTES + 5 + 4
RIGID_BODY = struct.Struct("<i3f4ffh")  # 38 bytes
SUFFIX = struct.Struct("<IIdQQQ")  # timecode, sub-frame, timestamp, mid-exposure, data received, transmit
PRECISION = struct.Struct("<II")
TAIL = struct.Struct("<hi")  # params, end of data


@dataclass
class ServerInfo:
    app: str
    app_version: tuple[int, ...]
    natnet_version: tuple[int, ...]
    clock_hz: float
    data_port: int
    multicast: bool
    multicast_group: str


@dataclass
class FrameTiming:
    """A frame's suffix: its timecode, Motive's software timestamp and the host-clock ticks."""

    timecode: int
    timecode_sub: int
    timestamp: float  # s since Motive started
    mid_exposure: int  # ticks; 0: not measured
    data_received: int
    transmit: int
    params: int
    precision_s: int | None = None  # NatNet 4.1+, when present
    precision_frac: int | None = None

    def software_latency(self, clock_hz: float) -> float:
        """Motive's processing: data received -> transmit [s]."""
        return (self.transmit - self.data_received) / clock_hz

    def system_latency(self, clock_hz: float) -> float:
        """Camera mid-exposure -> transmit [s]; NaN when mid-exposure was not measured."""
        return (self.transmit - self.mid_exposure) / clock_hz if self.mid_exposure else float("nan")

    def latency(self, clock_hz: float) -> float:
        """What is known of capture -> transmit: the system latency, else the software latency."""
        return self.system_latency(clock_hz) if self.mid_exposure else self.software_latency(clock_hz)


@dataclass
class Frame:
    number: int
    bodies: dict[int, tuple[np.ndarray, np.ndarray, bool]]  # id -> (pos, quat wxyz, tracking valid)
    timing: FrameTiming


def connect_packet() -> bytes:
    return struct.pack("<HH", NAT_CONNECT, CONNECT_PAYLOAD_BYTES) + bytes(CONNECT_PAYLOAD_BYTES)


def parse_server_info(data: bytes) -> ServerInfo | None:
    """A NAT_SERVERINFO datagram, else None (clock frequency 0 when a pre-3.0 server sent none)."""
    if len(data) < 4 + SENDER_BYTES or struct.unpack_from("<H", data, 0)[0] != NAT_SERVERINFO:
        return None
    p = data[4:]
    app = p[:256].split(b"\0", 1)[0].decode("utf-8", "replace")
    app_version, natnet = tuple(p[256:260]), tuple(p[260:264])
    if len(p) < SERVER_INFO_BYTES:
        return ServerInfo(app, app_version, natnet, 0.0, 0, False, "")
    freq, port, multicast = struct.unpack_from("<QH?", p, SENDER_BYTES)
    group = ".".join(str(b) for b in p[SENDER_BYTES + 11:SENDER_BYTES + 15])
    return ServerInfo(app, app_version, natnet, float(freq), int(port), bool(multicast), group)


class _Short(Exception):
    pass


class _Reader:
    def __init__(self, data: bytes, start: int, end: int):
        self.data, self.pos, self.end = data, start, end

    def take(self, n: int) -> int:
        if n < 0 or self.pos + n > self.end:
            raise _Short
        at = self.pos
        self.pos += n
        return at

    def unpack(self, st: struct.Struct) -> tuple:
        return st.unpack_from(self.data, self.take(st.size))

    def i32(self) -> int:
        return self.unpack(_I32)[0]

    def count(self) -> int:
        n = self.i32()
        if n < 0 or n > 1_000_000:
            raise _Short
        return n

    def cstr(self) -> None:
        end = self.data.find(b"\0", self.pos, self.end)
        if end < 0:
            raise _Short
        self.pos = end + 1


_I32 = struct.Struct("<i")


def _channels(r: _Reader) -> None:
    """A force plate or device: int32 id, int32 channels, per channel int32 n and n float32."""
    r.take(4)
    for _ in range(r.count()):
        r.take(4 * r.count())


def parse_frame(data: bytes, version: tuple[int, int]) -> Frame | None:
    """A frame-of-data datagram of the given NatNet (major, minor) stream, else None (another
    message, or a frame that does not walk to its declared end in that version's layout)."""
    if len(data) < 4:
        return None
    msg, size = struct.unpack_from("<HH", data, 0)
    if msg != NAT_FRAMEOFDATA or len(data) < 4 + size:
        return None
    major, minor = version
    sized = (major, minor) >= (4, 1)
    r = _Reader(data, 4, 4 + size)
    try:
        number = r.i32()

        def section(walk) -> None:
            n = r.count()
            declared = r.i32() if sized else None
            start = r.pos
            walk(n)
            if declared is not None and r.pos - start != declared:
                raise _Short

        def marker_sets(n):
            for _ in range(n):
                r.cstr()
                r.take(12 * r.count())

        bodies = {}

        def rigid_bodies(n):
            for _ in range(n):
                rid, px, py, pz, qx, qy, qz, qw, _err, params = r.unpack(RIGID_BODY)
                bodies[rid] = (np.array([px, py, pz]), np.array([qw, qx, qy, qz]), bool(params & 1))

        section(marker_sets)
        section(lambda n: r.take(12 * n))  # legacy unlabeled markers
        section(rigid_bodies)
        if sized:  # skeletons, assets, labeled markers, force plates, devices: by their byte size
            for _ in range(5):
                r.count()
                r.take(r.i32())
        else:
            def skeletons(n):
                for _ in range(n):
                    r.take(4)
                    r.take(RIGID_BODY.size * r.count())

            section(skeletons)
            section(lambda n: r.take(26 * n))  # labeled markers
            section(lambda n: [_channels(r) for _ in range(n)])  # force plates
            section(lambda n: [_channels(r) for _ in range(n)])  # devices
        tc, tc_sub, stamp, mid, received, transmit = r.unpack(SUFFIX)
        prec = r.unpack(PRECISION) if sized and r.end - r.pos == PRECISION.size + TAIL.size else (None, None)
        params, _eod = r.unpack(TAIL)
        if r.pos != r.end:
            raise _Short
    except (_Short, struct.error):
        return None
    return Frame(number, bodies, FrameTiming(tc, tc_sub, stamp, mid, received, transmit, params, *prec))


def query_server(server: str, command_port: int, timeout: float = 0.5, tries: int = 3) -> ServerInfo:
    """Motive's NAT_SERVERINFO answer to a NAT_CONNECT (one error line when none comes)."""
    where = f"natnet {server}:{command_port}"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        s.settimeout(timeout)
        for _ in range(tries):
            try:
                s.sendto(connect_packet(), (server, command_port))
                while True:
                    info = parse_server_info(s.recvfrom(65536)[0])
                    if info is not None:
                        break
            except socket.timeout:
                continue
            except OSError as e:
                raise InputError(where, None, f"cannot reach Motive's command port ({e})") from None
            if info.natnet_version[:2] < (3, 0):
                raise InputError(where, "NatNet version", f"is {'.'.join(map(str, info.natnet_version))}; frames "
                                 "carry timestamps from NatNet 3.0 (Motive 2.0) on")
            if info.clock_hz <= 0:
                raise InputError(where, "HighResClockFrequency", "is missing or 0: frame timestamps cannot be read")
            return info
    raise InputError(where, None, f"no answer to NAT_CONNECT in {tries} tries; is Motive running with streaming "
                     "on, and the address right?")


class NatNetMocap:
    """The object's rigid body from Motive: asks ``server``'s command port for the stream's version
    and clock, then listens on the data port (1511; the one Motive reports)."""

    def __init__(self, server: str, port: int, rigid_body: int, clock, command_port: int = 1510):
        self.server, self.port_num, self.rigid_body, self.clock = server, int(port), int(rigid_body), clock
        self.command_port = int(command_port)
        self.info: ServerInfo | None = None
        self._latest: ObjectPose | None = None
        self._rows: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t_last = -np.inf
        self.frames = self.dropped = 0

    def _listen_on(self, port: int) -> None:
        self.port_num = int(port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind(("", self.port_num))
        except OSError as e:
            self.sock.close()
            raise InputError(f"udp port {self.port_num}", None, f"cannot listen for NatNet frames ({e})") from None
        self.sock.settimeout(0.05)

    def start(self) -> None:
        self._listen_on(self.port_num)  # before asking: Motive may stream as soon as it answers
        try:
            self.info = query_server(self.server, self.command_port)
            if self.info.data_port and self.info.data_port != self.port_num:
                self.sock.close()
                self._listen_on(self.info.data_port)
            if self.info.multicast:
                self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                     socket.inet_aton(self.info.multicast_group) + socket.inet_aton("0.0.0.0"))
        except OSError as e:
            self.sock.close()
            raise InputError(f"multicast group {self.info.multicast_group}", None,
                             f"cannot join it for NatNet frames ({e})") from None
        except InputError:
            self.sock.close()
            raise
        self._thread = threading.Thread(target=self._listen, daemon=True, name="natnet")
        self._thread.start()

    def _listen(self) -> None:
        version = tuple(self.info.natnet_version[:2])
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            arrival = self.clock.now()
            frame = parse_frame(data, version)
            if frame is None:
                self.dropped += int(len(data) >= 2 and struct.unpack_from("<H", data, 0)[0] == NAT_FRAMEOFDATA)
                continue
            self._receive(frame, arrival)

    def _receive(self, frame: Frame, arrival: float) -> None:
        hz, tm = self.info.clock_hz, frame.timing
        captured = arrival - tm.latency(hz)
        pos, quat, tracked = frame.bodies.get(self.rigid_body, (np.full(3, np.nan), np.full(4, np.nan), False))
        quat = quat / np.linalg.norm(quat) if tracked else quat
        arrival = max(arrival, np.nextafter(self._t_last, np.inf))  # the log's times strictly increase
        self._t_last = arrival
        row = {"t": arrival, "t_capture": captured, "natnet_frame": frame.number, "tracked": tracked,
               "object_pos": pos if tracked else np.full(3, np.nan),
               "object_quat": quat if tracked else np.full(4, np.nan), "latency_s": tm.latency(hz),
               "software_latency_s": tm.software_latency(hz), "system_latency_s": tm.system_latency(hz),
               "mid_exposure_ticks": tm.mid_exposure, "data_received_ticks": tm.data_received,
               "transmit_ticks": tm.transmit, "clock_hz": hz, "motive_timestamp_s": tm.timestamp,
               "timecode": tm.timecode, "timecode_sub": tm.timecode_sub}
        with self._lock:
            self._rows.append(("/mocap/natnet", row))
        if tracked:  # after its row: a pose read is always in the rows drained after it
            self._latest = ObjectPose(captured, pos, quat, 0.0)
            self.frames += 1

    def read(self) -> ObjectPose | None:
        return self._latest

    def log_rows(self) -> list[tuple[str, dict]]:
        """The frames received since the last call, one ``/mocap/natnet`` row each."""
        with self._lock:
            rows, self._rows = self._rows, []
        return rows

    def stop(self) -> None:
        self._stop.set()
        if hasattr(self, "sock"):
            self.sock.close()

    def config(self) -> dict:
        cfg = {"mocap": "natnet", "server": self.server, "command_port": self.command_port, "port": self.port_num,
               "rigid_body": self.rigid_body, "frames": self.frames, "dropped_frames": self.dropped}
        if self.info is not None:
            cfg.update(motive=self.info.app, motive_version=list(self.info.app_version),
                       natnet_version=list(self.info.natnet_version), clock_hz=self.info.clock_hz,
                       multicast=self.info.multicast, multicast_group=self.info.multicast_group)
        return cfg
