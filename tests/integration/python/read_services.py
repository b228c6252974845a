"""Reads softarm/marker and softarm/command with the iceoryx2 PyPI package, using only the
layouts of shared/docs/wire-format.md; prints `READY python` once subscribed, then one JSON
line per received sample, and exits after 3 s without a new sample (or 120 s in all). A
marker of no frame (frame_seq = NO_FRAME, lockstep only) is printed with "frame_seq": null.

Usage: SOFTARM_IOX2_PREFIX=<prefix> python3 read_services.py
"""

import ctypes
import json
import os
import struct
import sys
import time

import iceoryx2 as iox2

# frame_seq of a sample with no camera frame behind it (wire-format.md, "Sentinels").
NO_FRAME = 2**64 - 1


class MarkerSample(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("frame_seq", ctypes.c_uint64),
        ("t_capture_ns", ctypes.c_uint64),
        ("position_m", ctypes.c_double * 3),
        ("velocity_m_s", ctypes.c_double * 3),
        ("flags", ctypes.c_uint32),
        ("_pad", ctypes.c_uint8 * 4),
    ]

    @staticmethod
    def type_name():
        return "MarkerSample"


class PressureCommand(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("frame_seq", ctypes.c_uint64),
        ("t_tick_ns", ctypes.c_uint64),
        ("t_capture_ns", ctypes.c_uint64),
        ("t_camera_publish_ns", ctypes.c_uint64),
        ("t_estimator_receive_ns", ctypes.c_uint64),
        ("t_estimator_publish_ns", ctypes.c_uint64),
        ("t_smc_receive_ns", ctypes.c_uint64),
        ("t_smc_publish_ns", ctypes.c_uint64),
        ("setpoint_seq", ctypes.c_uint64),
        ("pressures_pa", ctypes.c_double * 6),
        ("flags", ctypes.c_uint32),
        ("_pad", ctypes.c_uint8 * 4),
    ]

    @staticmethod
    def type_name():
        return "PressureCommand"


assert ctypes.sizeof(MarkerSample) == 88 and ctypes.alignment(MarkerSample) == 8
assert ctypes.sizeof(PressureCommand) == 144 and ctypes.alignment(PressureCommand) == 8


def bits(values):
    """The IEEE-754 bit patterns of doubles, so that the test compares them exactly."""
    return [struct.unpack("<Q", struct.pack("<d", v))[0] for v in values]


def open_subscriber(node, name, payload, deadline):
    """Opens the service (created by the softarm processes) and a subscriber; retries."""
    while True:
        try:
            service = (node.service_builder(iox2.ServiceName.new(name))
                       .publish_subscribe(payload).open())
            return service.subscriber_builder().create()
        except Exception as e:  # the service does not exist yet
            if time.monotonic() > deadline:
                sys.exit(f"cannot open {name}: {e}")
            time.sleep(0.05)


def main():
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(os.environ.get("SOFTARM_IOX2_PREFIX", "softarm_"))
    # softarm removes dead nodes with each one's event mechanism (wire-format.md).
    cfg.global_cfg.node.cleanup_dead_nodes_on_creation = False
    cfg.global_cfg.node.cleanup_dead_nodes_on_destruction = False
    node = iox2.NodeBuilder.new().config(cfg).create(iox2.ServiceType.Ipc)
    deadline = time.monotonic() + 60
    marker = open_subscriber(node, "softarm/marker", MarkerSample, deadline)
    command = open_subscriber(node, "softarm/command", PressureCommand, deadline)
    print("READY python", flush=True)
    start = last = time.monotonic()
    while time.monotonic() - last < 3 and time.monotonic() - start < 120:
        got = False
        for kind, sub in (("marker", marker), ("command", command)):
            while True:
                sample = sub.receive()
                if sample is None:
                    break
                got = True
                p = sample.payload().contents
                if kind == "marker":
                    rec = {"kind": kind, "seq": p.seq, "frame_seq": None if p.frame_seq == NO_FRAME else p.frame_seq,
                           "position_bits": bits(p.position_m), "flags": p.flags}
                else:
                    rec = {"kind": kind, "seq": p.seq, "t_tick_ns": p.t_tick_ns,
                           "pressure_bits": bits(p.pressures_pa)}
                sample.delete()
                print(json.dumps(rec), flush=True)
        if got:
            last = time.monotonic()
        else:
            time.sleep(0.001)


main()
