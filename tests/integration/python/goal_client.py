"""Drives the arm of an external run (launch/scenarios/external.toml) through a few goals.

Sends each goal on softarm/goal, prints the answer from softarm/goal-status, and for an
accepted goal waits until the estimated tip (softarm/state) has had 0.5 s to settle after the
announced arrival, then prints where the tip is. Uses only the layouts of
shared/docs/wire-format.md ("Goals: commands from outside"). One JSON line per event.

Usage: SOFTARM_IOX2_PREFIX=<prefix of the run> python3 goal_client.py
"""

import ctypes
import json
import os
import sys
import time

import iceoryx2 as iox2


class Goal(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("client_id", ctypes.c_uint64),
        ("target_m", ctypes.c_double * 3),
        ("duration_s", ctypes.c_double),
        ("max_speed_m_s", ctypes.c_double),
    ]

    @staticmethod
    def type_name():
        return "Goal"


class GoalStatus(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("client_id", ctypes.c_uint64),
        ("goal_seq", ctypes.c_uint64),
        ("t_start_ns", ctypes.c_uint64),
        ("t_arrival_ns", ctypes.c_uint64),
        ("target_m", ctypes.c_double * 3),
        ("status", ctypes.c_uint32),
        ("reason", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "GoalStatus"


class StateEstimate(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("frame_seq", ctypes.c_uint64),
        ("t_capture_ns", ctypes.c_uint64),
        ("t_camera_publish_ns", ctypes.c_uint64),
        ("t_estimator_receive_ns", ctypes.c_uint64),
        ("t_estimator_publish_ns", ctypes.c_uint64),
        ("t_state_ns", ctypes.c_uint64),
        ("tip_position_m", ctypes.c_double * 3),
        ("tip_velocity_m_s", ctypes.c_double * 3),
        ("q", ctypes.c_double * 6),
        ("qd", ctypes.c_double * 6),
        ("innovation_m", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("_pad", ctypes.c_uint8 * 4),
    ]

    @staticmethod
    def type_name():
        return "StateEstimate"


assert ctypes.sizeof(Goal) == 64 and ctypes.sizeof(GoalStatus) == 80
assert ctypes.sizeof(StateEstimate) == 224

ACCEPTED, REFUSED = 1, 2
REASONS = {0: "none", 1: "malformed", 2: "above the mount", 3: "outside the workspace",
           4: "not reachable", 5: "too fast", 6: "not external", 7: "queue full"}
CLIENT_ID = 42
# (target, m; duration, s: 0 = as fast as the run allows). The third is beyond the arm's reach.
GOALS = [
    ([0.16, 0.0, 0.53], 0.0),
    ([0.10, 0.0, 0.57], 2.0),
    ([0.0, 0.0, 1.5], 0.0),
    ([0.0, 0.0, 0.56], 0.0),
]


def opened(node, name, payload, deadline):
    """The service, once the softarm processes have created it (open() fails until then)."""
    while True:
        try:
            return (node.service_builder(iox2.ServiceName.new(name))
                    .publish_subscribe(payload).open())
        except Exception as e:
            if time.monotonic() > deadline:
                sys.exit(f"cannot open {name}: {e}")
            time.sleep(0.05)


def latest(subscriber, last):
    """The newest sample's payload (a copy), draining the subscriber; `last` if none."""
    while True:
        sample = subscriber.receive()
        if sample is None:
            return last
        last = type(sample.payload().contents).from_buffer_copy(sample.payload().contents)
        sample.delete()


def main():
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(os.environ.get("SOFTARM_IOX2_PREFIX", "softarm_"))
    # softarm removes dead nodes with each one's event mechanism (wire-format.md).
    cfg.global_cfg.node.cleanup_dead_nodes_on_creation = False
    cfg.global_cfg.node.cleanup_dead_nodes_on_destruction = False
    node = iox2.NodeBuilder.new().config(cfg).create(iox2.ServiceType.Ipc)
    deadline = time.monotonic() + 60
    status = opened(node, "softarm/goal-status", GoalStatus, deadline).subscriber_builder().create()
    state = opened(node, "softarm/state", StateEstimate, deadline).subscriber_builder().create()
    # Last: a lockstep external run starts once a client publishes on softarm/goal.
    goals = opened(node, "softarm/goal", Goal, deadline).publisher_builder().create()
    tip = None
    for seq, (target, duration_s) in enumerate(GOALS, start=1):
        goal = Goal(seq=seq, t_ns=time.monotonic_ns(), client_id=CLIENT_ID,
                    target_m=(ctypes.c_double * 3)(*target), duration_s=duration_s)
        goals.send_copy(goal)
        reply = None
        while reply is None:
            if time.monotonic() > deadline + 120:
                sys.exit(f"no status for goal {seq}")
            sample = status.receive()
            if sample is None:
                time.sleep(0.001)
                continue
            s = sample.payload().contents
            if s.client_id == CLIENT_ID and s.goal_seq == seq:
                reply = GoalStatus.from_buffer_copy(s)
            sample.delete()
        print(json.dumps({"event": "status", "goal_seq": seq, "target_m": target,
                          "accepted": reply.status == ACCEPTED, "reason": reply.reason,
                          "why": REASONS.get(reply.reason, "?"),
                          "t_start_ns": reply.t_start_ns, "t_arrival_ns": reply.t_arrival_ns}),
              flush=True)
        if reply.status != ACCEPTED:
            continue
        # The state's stamps are on the clock of t_arrival_ns (simulated in lockstep).
        settled_ns = reply.t_arrival_ns + 500_000_000
        while tip is None or tip.t_ns < settled_ns:
            if time.monotonic() > deadline + 120:
                sys.exit(f"the run ended before goal {seq} was reached")
            tip = latest(state, tip)
            time.sleep(0.002)
        error = sum((a - b) ** 2 for a, b in zip(tip.tip_position_m, target)) ** 0.5
        print(json.dumps({"event": "reached", "goal_seq": seq, "t_ns": tip.t_ns,
                          "tip_m": list(tip.tip_position_m), "error_m": error}), flush=True)


main()
