#!/usr/bin/env python3
"""Reference sender of camera-udp's marker datagram (version 1; processes/camera-udp/README.md).

Standard library only. A lab adapts it to its motion-capture SDK by calling `send_marker`
from the SDK's frame callback (OptiTrack NatNet, Vicon DataStream and Qualisys RT all hand
over a frame number, a time stamp and a marker position):

    sock = open_socket("127.0.0.1", 9870)
    def on_frame(frame):                                  # the SDK's callback
        send_marker(sock, frame.number, time.monotonic_ns(), frame.marker_xyz)

Modes of this script:
  --from-rig   drive it from the simulated rig's truth (softarm/rig of rig-sim, read with the
               iceoryx2 Python package), as a camera would see it: --rate frames per second,
               Gaussian noise --noise-m per axis, delivery --delay-ms after capture. Capture
               stamps are the rig's CLOCK_MONOTONIC stamps (rig.toml: clock = "monotonic").
  --demo       a marker going round a circle, for trying camera-udp without a rig.
"""

import argparse
import collections
import ctypes
import os
import random
import socket
import struct
import sys
import time
import zlib

MAGIC = b"SAMK"
VERSION = 1
FLAG_VALID = 1 << 0
FLAG_HAS_VELOCITY = 1 << 1
_LAYOUT = struct.Struct("<4sHHQQ3d3d")  # 72 bytes, then the CRC-32 of those bytes
assert _LAYOUT.size == 72


def encode(seq, t_capture_ns, position, velocity=None, valid=True):
    """The 76 bytes of one datagram: magic, version, flags, seq, capture time (ns), position,
    velocity (zeros without one), CRC-32 (zlib's, IEEE) of the first 72 bytes."""
    flags = (FLAG_VALID if valid else 0) | (FLAG_HAS_VELOCITY if velocity is not None else 0)
    v = velocity if velocity is not None else (0.0, 0.0, 0.0)
    body = _LAYOUT.pack(MAGIC, VERSION, flags, seq & (2**64 - 1), t_capture_ns,
                        *position, *v)
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def open_socket(host, port):
    """A UDP socket connected to camera-udp (a connected socket reports a closed port)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect((host, port))
    return s


def send_marker(sock, seq, t_capture_ns, position, velocity=None, valid=True):
    """Sends one marker; returns False if the receiver's port is closed (not listening)."""
    try:
        sock.send(encode(seq, t_capture_ns, position, velocity, valid))
        return True
    except ConnectionRefusedError:
        return False


class RigState(ctypes.Structure):
    """softarm/rig's payload, as in shared/docs/wire-format.md."""
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("tip_position_m", ctypes.c_double * 3),
        ("tip_velocity_m_s", ctypes.c_double * 3),
        ("q", ctypes.c_double * 12),
        ("chamber_pa", ctypes.c_double * 6),
        ("commanded_pa", ctypes.c_double * 6),
        ("contact_force_n", ctypes.c_double * 3),
        ("flags", ctypes.c_uint32),
        ("_pad", ctypes.c_uint8 * 4),
    ]

    @staticmethod
    def type_name():
        return "RigState"


def rig_subscriber(prefix, timeout_s):
    import iceoryx2 as iox2  # only this mode needs it
    assert ctypes.sizeof(RigState) == 288
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(prefix)
    node = iox2.NodeBuilder.new().config(cfg).create(iox2.ServiceType.Ipc)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            service = (node.service_builder(iox2.ServiceName.new("softarm/rig"))
                       .publish_subscribe(RigState).open())
            return node, service.subscriber_builder().create()
        except Exception as e:  # rig-sim has not created it yet
            if time.monotonic() > deadline:
                sys.exit(f"mocap_udp_sender: cannot open softarm/rig: {e}")
            time.sleep(0.05)


def latest(sub):
    """The newest rig state (t_ns, tip), draining the subscriber; None if nothing new."""
    last = None
    while True:
        s = sub.receive()
        if s is None:
            return last
        p = s.payload().contents
        last = (p.t_ns, tuple(p.tip_position_m))
        s.delete()


def sleep_until(t_ns):
    dt = (t_ns - time.monotonic_ns()) * 1e-9
    if dt > 0:
        time.sleep(dt)


def from_rig(args, sock):
    node, sub = rig_subscriber(args.prefix, args.open_timeout_s)
    print("READY mocap_udp_sender", flush=True)
    rng = random.Random(args.seed)
    period = int(1e9 / args.rate)
    delay = int(args.delay_ms * 1e6)
    pending = collections.deque()  # (delivery time, seq, capture time, position)
    seq, sent_ok, last_new = 0, 0, time.monotonic()
    next_frame = time.monotonic_ns()
    while True:
        wake = min(next_frame, pending[0][0]) if pending else next_frame
        sleep_until(wake)
        now = time.monotonic_ns()
        if now >= next_frame:
            next_frame += period
            state = latest(sub)
            if state is not None:
                last_new = time.monotonic()
                t_ns, tip = state
                noisy = tuple(x + rng.gauss(0.0, args.noise_m) for x in tip)
                pending.append((t_ns + delay, seq, t_ns, noisy))
                seq += 1
            elif time.monotonic() - last_new > args.idle_exit_s:
                return  # the rig stopped
        while pending and pending[0][0] <= time.monotonic_ns():
            _, s, t_capture, pos = pending.popleft()
            if send_marker(sock, s, t_capture, pos):
                sent_ok += 1
            elif args.exit_when_receiver_gone and sent_ok >= 50:
                return  # camera-udp was listening and stopped
            else:
                sent_ok = 0


def demo(args, sock):
    import math
    print("READY mocap_udp_sender", flush=True)
    period = 1.0 / args.rate
    seq = 0
    while True:
        t = time.monotonic_ns()
        a = 2 * math.pi * seq * period / 8.0
        send_marker(sock, seq, t, (0.12 * math.cos(a), 0.12 * math.sin(a), 0.53))
        seq += 1
        time.sleep(period)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--from-rig", action="store_true", help="the simulated rig's true tip")
    mode.add_argument("--demo", action="store_true", help="a marker on a circle")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=9870)
    ap.add_argument("--prefix", default=os.environ.get("SOFTARM_IOX2_PREFIX", "softarm_"),
                    help="the run's iceoryx2 prefix (default: $SOFTARM_IOX2_PREFIX)")
    ap.add_argument("--rate", type=float, default=120.0, help="frames per second")
    ap.add_argument("--noise-m", type=float, default=0.5e-3, help="noise sigma per axis, m")
    ap.add_argument("--delay-ms", type=float, default=8.0, help="capture to sending, ms")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--open-timeout-s", type=float, default=60.0)
    ap.add_argument("--idle-exit-s", type=float, default=3.0,
                    help="exit when the rig published nothing for this long")
    ap.add_argument("--exit-when-receiver-gone", action="store_true",
                    help="exit when camera-udp, after listening, closes its port")
    args = ap.parse_args()
    sock = open_socket(args.host, args.port)
    try:
        (from_rig if args.from_rig else demo)(args, sock)
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
