#!/usr/bin/env python3
"""Reference driver for the TCL-RL exec protocol, version 1 (PLUGIN.md).

Standard library only. It "is" a robot: a torque-driven pendulum with
Gymnasium Pendulum-v1's equations (the same as the actor's native
`pendulum` / `pendulum-p` tasks, step for step), spoken to over stdin and
stdout with u32-little-endian-length-prefixed UTF-8 JSON frames. Copy it as
the skeleton of a real driver: replace `Pendulum` with the robot's I/O.

Run it as an actor env:  tcl actor --env 'exec:python3 actor/py/robot_driver.py' ...
Try it by hand:           python3 actor/py/robot_driver.py --selftest

Flags to misbehave (for the actor's tests; each counts the steps this
process has completed, over all its episodes):
  --crash-after N      exit(3) on receiving step N+1, without replying
  --hang-after N       never reply to step N+1 (keep reading and logging)
  --late-reply         with --hang-after: send the withheld step reply just
                       before the reply to the next request
  --garbage-after N    reply to step N+1 with a malformed message (--garbage)
  --error-after N      reply to step N+1 with an `error` message
  --bad-version [V]    announce protocol version V (default 2) in the hello
  --log PATH           append every received message to PATH, one JSON per line
  --ignore-close       ignore close, end of input and SIGTERM (tests the
                       actor's escalation to SIGKILL)
"""

import argparse
import json
import math
import os
import random
import signal
import struct
import sys
import time

PROTOCOL_VERSION = 1


def f32(x):
    """Rounds a Python float to the nearest 32-bit float (observations,
    actions and rewards are f32 on the actor's side)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


# --- framing ---------------------------------------------------------------

def read_frame(stream):
    """One message (a dict) or None at the end of input."""
    head = stream.read(4)
    if not head:
        return None
    if len(head) < 4:
        raise EOFError("input ended inside a length prefix")
    (n,) = struct.unpack("<I", head)
    body = stream.read(n)
    if len(body) < n:
        raise EOFError("input ended inside a frame")
    return json.loads(body.decode("utf-8"))


def write_raw(stream, body):
    stream.write(struct.pack("<I", len(body)) + body)
    stream.flush()


def write_frame(stream, msg):
    # allow_nan=False: NaN/Infinity are not JSON; a sensor NaN must become an error.
    write_raw(stream, json.dumps(msg, allow_nan=False, separators=(",", ":")).encode("utf-8"))


# --- the "robot" -------------------------------------------------------------

G, M, L, DT = 10.0, 1.0, 1.0, 0.05
MAX_SPEED, MAX_TORQUE, MAX_EPISODE_STEPS = 8.0, 2.0, 200


def angle_normalize(x):
    return ((x + math.pi) % (2.0 * math.pi)) - math.pi


def field(name, size, low, high):
    # null bounds mean unbounded; finite ones are written as f32 values.
    return {"name": name, "size": size, "low": None if low is None else f32(low), "high": None if high is None else f32(high)}


def make_spec(task):
    obs = [field("cos_theta", 1, -1.0, 1.0), field("sin_theta", 1, -1.0, 1.0)]
    if task == "pendulum":
        obs.append(field("theta_dot", 1, -MAX_SPEED, MAX_SPEED))
    return {
        "name": task,
        "obs": obs,
        "action_dim": 1,
        "action_low": [f32(-MAX_TORQUE)],
        "action_high": [f32(MAX_TORQUE)],
        "max_episode_steps": MAX_EPISODE_STEPS,
        "control_period_s": DT,
        "info": ["torque"],
        "privileged": [field("theta", 1, -math.pi, math.pi), field("theta_dot", 1, -MAX_SPEED, MAX_SPEED)],
        "init_state": [field("theta", 1, -100.0, 100.0), field("theta_dot", 1, -MAX_SPEED, MAX_SPEED)],
    }


class Pendulum:
    """Pendulum-v1, with the actor's precision: the state is a double; the
    torque terms are single precision, as numpy computes them for a float32
    action."""

    def __init__(self, task):
        self.full = task == "pendulum"
        self.theta = 0.0
        self.theta_dot = 0.0
        self.steps = 0

    def reset(self, seed, state):
        if state is not None:
            self.theta, self.theta_dot = float(state[0]), float(state[1])
        else:
            rng = random.Random(seed)
            self.theta = rng.uniform(-math.pi, math.pi)
            self.theta_dot = rng.uniform(-1.0, 1.0)
        self.steps = 0
        return self.observation(), self.info(0.0), [self.theta, self.theta_dot]

    def step(self, action):
        u = f32(min(max(f32(action[0]), -MAX_TORQUE), MAX_TORQUE))
        th, thdot = self.theta, self.theta_dot
        torque_cost = f32(f32(0.001) * f32(u * u))
        a = angle_normalize(th)
        cost = a * a + 0.1 * (thdot * thdot) + torque_cost
        # Semi-implicit Euler: the speed first (clipped), then the angle with the new speed.
        torque_term = f32(f32(3.0 / (M * L * L)) * u)
        new_thdot = min(max(thdot + (3.0 * G / (2.0 * L) * math.sin(th) + torque_term) * DT, -MAX_SPEED), MAX_SPEED)
        self.theta = th + new_thdot * DT
        self.theta_dot = new_thdot
        self.steps += 1
        truncated = self.steps >= MAX_EPISODE_STEPS
        return self.observation(), f32(-cost), False, truncated, self.info(u)

    def observation(self):
        obs = [f32(math.cos(self.theta)), f32(math.sin(self.theta))]
        if self.full:
            obs.append(f32(self.theta_dot))
        return obs

    def info(self, torque):
        return {"scalars": [torque], "privileged": [f32(angle_normalize(self.theta)), f32(self.theta_dot)]}

    def safe_stop(self):
        # A real driver: command zero velocity / hold position, engage brakes.
        pass


# --- the protocol loop -------------------------------------------------------

def garbage(kind, reply):
    """A malformed step reply of the given kind (bytes of a frame body, or
    None when the bytes go straight to stdout)."""
    if kind == "reward":
        reply["reward"] = "abc"
    elif kind == "obs-length":
        reply["obs"] = reply["obs"][:-1]
    elif kind == "not-json":
        return b"this is not JSON"
    elif kind == "stdout-text":
        return None
    return json.dumps(reply, separators=(",", ":")).encode("utf-8")


def linger(args):
    """Exit after close (or, with --ignore-close, refuse to)."""
    while args.ignore_close:
        time.sleep(3600)
    return 0


def serve(args, inp, out):
    log = open(args.log, "a", buffering=1) if args.log else None

    def note(msg):
        if log:
            log.write(json.dumps(msg, separators=(",", ":")) + "\n")

    note({"type": "_start", "pid": os.getpid()})
    robot = Pendulum(args.task)
    version = args.bad_version if args.bad_version is not None else PROTOCOL_VERSION
    write_frame(out, {"type": "hello", "protocol": version, "spec": make_spec(args.task), "driver": "robot_driver.py (simulated pendulum)"})
    done = 0          # steps completed by this process
    withheld = None   # a step reply held back by --hang-after
    hung = False
    while True:
        msg = read_frame(inp)
        if msg is None:  # end of input: the actor is gone; stop and exit
            robot.safe_stop()
            return linger(args)
        note(msg)
        kind = msg.get("type")
        if kind == "close":
            robot.safe_stop()
            return linger(args)
        if kind == "safe_stop":
            robot.safe_stop()
            print(f"safe_stop: {msg.get('reason', '')}", file=sys.stderr, flush=True)
            continue
        if withheld is not None and args.late_reply:
            write_frame(out, withheld)
        withheld = None
        if kind == "reset":
            obs, info, state = robot.reset(msg.get("seed", 0), msg.get("state"))
            write_frame(out, {"type": "reset", "id": msg["id"], "obs": obs, "info": info, "state": state})
        elif kind == "step":
            if done == args.crash_after:
                print(f"simulated crash at step {done + 1}", file=sys.stderr, flush=True)
                os._exit(3)
            if args.delay > 0:
                time.sleep(args.delay)
            if done == args.error_after:
                done += 1
                write_frame(out, {"type": "error", "id": msg["id"], "message": "simulated joint limit: motors stopped"})
                continue
            obs, reward, terminated, truncated, info = robot.step(msg["action"])
            reply = {"type": "step", "id": msg["id"], "obs": obs, "reward": reward, "terminated": terminated, "truncated": truncated, "info": info}
            if done == args.hang_after and not hung:
                hung = True
                withheld = reply
                done += 1
                print(f"hanging on step {done}", file=sys.stderr, flush=True)
                continue
            if done == args.garbage_after:
                done += 1
                body = garbage(args.garbage, reply)
                if body is None:
                    out.write(b"oops, a print() went to stdout\n")
                    out.flush()
                else:
                    write_raw(out, body)
                continue
            done += 1
            write_frame(out, reply)
        else:
            write_frame(out, {"type": "error", "id": msg.get("id"), "message": f"unknown message type {kind!r}"})


def selftest():
    """Runs one episode against itself through pipes in memory (no actor)."""
    import io
    robot = Pendulum("pendulum-p")
    obs, _, _ = robot.reset(0, [math.pi, 0.0])
    total = 0.0
    for _ in range(MAX_EPISODE_STEPS):
        obs, r, _, trunc, _ = robot.step([1.0])
        total += r
    buf = io.BytesIO()
    write_frame(buf, {"type": "close"})
    buf.seek(0)
    assert read_frame(buf) == {"type": "close"}
    print(f"selftest ok: return {total:.3f}, truncated={trunc}")
    return 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=["pendulum-p", "pendulum"], default="pendulum-p")
    p.add_argument("--delay", type=float, default=0.0, help="seconds per step (a real control period)")
    p.add_argument("--crash-after", type=int, default=-1)
    p.add_argument("--hang-after", type=int, default=-1)
    p.add_argument("--late-reply", action="store_true")
    p.add_argument("--garbage-after", type=int, default=-1)
    p.add_argument("--garbage", choices=["reward", "obs-length", "not-json", "stdout-text"], default="reward")
    p.add_argument("--error-after", type=int, default=-1)
    p.add_argument("--bad-version", type=int, nargs="?", const=2, default=None)
    p.add_argument("--log")
    p.add_argument("--ignore-close", action="store_true")
    p.add_argument("--selftest", action="store_true")
    args = p.parse_args()
    if args.selftest:
        return selftest()
    if args.ignore_close:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    # stdout carries frames only: anything printed goes to stderr (the log).
    sys.stdout = sys.stderr
    try:
        return serve(args, inp, out)
    except (BrokenPipeError, EOFError) as e:
        print(f"the actor went away: {e}", file=sys.stderr)
        return 0


if __name__ == "__main__":
    sys.exit(main())
