"""The scenario library: each fault family during the standard bimanual carry (UR10e unless
named otherwise; lockstep clock, ``--clock realtime`` for the wall clock). Faults are added 0.5 s into the carry (see ``base``).

Common oracles of a fault that stops the carry: the supervisor names the arm and the kind,
both arms are at rest (physics) soon after the news, the carry completes after recovery with
the relative pose kept on the undisturbed runs, every command within limits, the command log
continuous, the healthy arm's RTDE stream without a gap, no collision.
"""

from __future__ import annotations

from urhil.controller.driver.robot_program import ProgramConfig
from urhil.emulator.arm.arm import ESTOP_DECEL, STOP_DECEL
from urhil.emulator.arm.script.moves import DEFAULT_STOP_DECEL
from urhil.scenarios import oracles as o
from urhil.scenarios import scene_oracles as so
from urhil.scenarios.base import Scenario

REGISTRY: dict[str, Scenario] = {}


def register(s: Scenario) -> Scenario:
    if s.name in REGISTRY:
        raise ValueError(f"scenario {s.name!r} registered twice")
    REGISTRY[s.name] = s
    return s


def get(name: str) -> Scenario:
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"no scenario {name!r}; one of {', '.join(sorted(REGISTRY))}") from None


def all_scenarios() -> list[Scenario]:
    return list(REGISTRY.values())


CMD_SOCKET = "socket:urhil_cmd"  # the robot program's command socket (controller/driver/urhil_control.script)

# Bounds. The scenarios run on the lockstep clock: every figure is in controller time and the same
# on any host (they replay bit for bit), so the bounds are tight: a little above the figure the
# run meets (the measured figure is in each comment), far below what a regression costs. On the
# real-time clock (``--clock realtime``, not run by the tests) the host's stalls add to every
# figure: the second, loose value of each bound is that clock's.
#
# mm, deg: relative pose of the TCPs over the completed carry runs; lockstep 0.268-0.305 mm /
# 0.030-0.066 deg (a stream a cycle out of step adds 0.5 mm at 0.25 m/s); real time on a loaded
# host up to 2.6 mm / 0.57 deg.
REL_MM, REL_DEG = 0.4, 0.08
REL_REALTIME = (3.0, 0.6)
# Both arms stopped after the news: within each arm's braking time plus one cycle (lockstep; see
# oracles.both_stopped_within), from the deceleration of the stop it gets (rad/s², leading joint):
HOLD = ProgramConfig().stop_acc  # the robot program's stopj: the controller's hold, its read timeout
ENDED = DEFAULT_STOP_DECEL  # the motion of a program that ended (a runtime exception)
PROTECTIVE = STOP_DECEL  # a protective (category 2) stop
ESTOP = ESTOP_DECEL  # an emergency (category 1) stop
STOP_MS = 600.0  # real time: at rest this soon after the news (a loaded host's stalls add to it)


def other(arm: str) -> str:
    return "right" if arm == "left" else "left"


def stop_and_recover(arm: str, kinds: set[str], decel: dict[str, float], *, healthy_stream: bool = True,
                     kind: str | None = None, delay: dict[str, float] | None = None) -> tuple[o.Oracle, ...]:
    out = [o.fault_reported(arm, kinds), o.both_stopped_within(STOP_MS, decel=decel, delay=delay),
           o.task_completed(min_recoveries=1), o.relative_pose_error(REL_MM, REL_DEG, realtime=REL_REALTIME),
           o.within_limits(), o.commands_continuous(), o.no_collision()]
    if healthy_stream:
        out.append(o.stream_no_gap(other(arm)))
    if kind:
        out.append(o.fault_injected(kind))
    return tuple(out)


def undisturbed(kind: str, *, arms: tuple[str, ...] = ("left", "right"), rel_mm: float = REL_MM,
                rel_deg: float = REL_DEG) -> tuple[o.Oracle, ...]:
    return (o.fault_injected(kind), o.no_fault(), o.task_completed(),
            o.relative_pose_error(rel_mm, rel_deg, realtime=REL_REALTIME),
            o.within_limits(), o.commands_continuous(), o.no_collision(), *(o.stream_no_gap(a) for a in arms))


# mm, deg: relative pose through a protective stop (held, not followed: 8-10 mm); lockstep UR10e
# 0.430-0.451 mm / 0.067 deg, UR10 0.740 mm / 0.047 deg; real time up to 1.1 mm / 0.22 deg on a
# loaded host. The healthy arm follows the stopped one to rest (no hold): it comes to rest no
# later than a hold would have stopped it (lockstep 108-112 ms after the news, its last approach
# at the follower's settle speed included; the stopped arm 64 ms).
STOP_KEPT_MM, STOP_KEPT_DEG = 0.8, 0.08
STOP_KEPT_REALTIME = (1.5, 0.6)

for arm in ("left", "right"):
    register(Scenario(
        f"protective_stop_{arm}",
        f"Protective stop (C153 code, injected text) on the {arm} arm mid-carry: the other arm follows it "
        "to rest at the relative pose (no regrasp), the lockout is waited out, unlocked, and the carry "
        "completes.",
        ({"kind": "protective_stop", "arm": arm},),
        (*stop_and_recover(arm, {"protective_stop"}, {arm: PROTECTIVE, other(arm): HOLD}, kind="protective_stop"),
         o.pose_kept_through_stop(STOP_KEPT_MM, STOP_KEPT_DEG, realtime=STOP_KEPT_REALTIME)),
        tags=("safety",)))

register(Scenario(
    "protective_stop_left_cb3",
    "Protective stop on the left arm of a UR10 (CB3, 125 Hz) cell mid-carry: as on the e-Series.",
    ({"kind": "protective_stop", "arm": "left"},),
    (*stop_and_recover("left", {"protective_stop"}, dict(left=PROTECTIVE, right=HOLD), kind="protective_stop"),
     o.pose_kept_through_stop(STOP_KEPT_MM, STOP_KEPT_DEG, realtime=STOP_KEPT_REALTIME)),
    model="ur10", tags=("safety",)))

register(Scenario(
    "estop_release_right",
    "Robot emergency stop on the right arm, released after 1 s: both arms stop (in real time the program's "
    "socket closes before the e-stop's state is out, so the news is control_link). The recovery decides on "
    "states newer than the fault: it waits for the release, powers the arm up, restarts the program, and "
    "the carry completes.",
    ({"kind": "robot_estop", "arm": "right", "duration": 1.0},),
    stop_and_recover("right", {"emergency_stop", "control_link", "program", "robot_mode", "command"},
                     dict(left=HOLD, right=ESTOP), kind="robot_estop"),
    tags=("safety",)))

register(Scenario(
    "latency_ramp_right",
    "Latency on the right arm's RTDE output ramping 5, 15, 30 ms (0.4 s each) mid-carry: the loop is paced "
    "by the left arm's states and keeps commanding both arms every cycle on the right arm's late states, "
    "below the stale limit and the robot programs' 100 ms read timeout: no stop, the relative pose kept. "
    "(A step to 350 ms, tried: the right arm goes stale and both stop; the re-planned carries run into "
    "the rest of the ramp until the carry gives up.)",
    tuple({"kind": "latency", "arm": "right", "channel": "rtde", "direction": "from_arm", "delay": d,
           "after": 0.4 * k, "duration": 0.39} for k, d in enumerate((0.005, 0.015, 0.03))),
    undisturbed("latency", arms=("left",)),
    tags=("network",)))

register(Scenario(
    "rtde_drop_burst_left",
    "A 500 ms burst of the left arm's RTDE output lost: the states stop, so do the loop's commands (it "
    "waits for both arms' states); a robot program's 100 ms read timeout (either arm's) or the 200 ms "
    "stale limit stops the carry, the other arm is held; the carry completes after recovery.",
    ({"kind": "drop", "arm": "left", "channel": "rtde", "direction": "from_arm", "p": 1.0, "duration": 0.5},),
    (*stop_and_recover("*", {"stale", "control_link", "program"}, dict(left=HOLD, right=HOLD),
                       healthy_stream=False, kind="drop"),
     o.stream_no_gap("right")),
    tags=("network",)))

register(Scenario(
    "rtde_drop_short_right",
    "A 10 ms burst (5 packages) of the right arm's RTDE output lost: below the supervisor's stale limit "
    "the carry goes on undisturbed, the relative pose kept.",
    ({"kind": "drop", "arm": "right", "channel": "rtde", "direction": "from_arm", "p": 1.0, "duration": 0.01},),
    (o.fault_injected("drop"), o.no_fault(), o.task_completed(),
     o.relative_pose_error(REL_MM, REL_DEG, realtime=REL_REALTIME), o.within_limits(), o.commands_continuous(),
     o.no_collision(), o.stream_no_gap("left")),
    tags=("network",)))

register(Scenario(
    "command_stall_left",
    "The left robot program's command socket stalls for 1 s: its read timeout stops that arm; the "
    "controller holds the right arm and completes the carry after restarting the program.",
    ({"kind": "stall", "arm": "left", "channel": CMD_SOCKET, "duration": 1.0},),
    stop_and_recover("left", {"program", "control_link", "stale"}, dict(left=HOLD, right=HOLD), kind="stall"),
    tags=("network",)))

register(Scenario(
    "rtde_disconnect_right",
    "The right arm's RTDE connection is closed (FIN) mid-carry: both arms stop; the driver reconnects, "
    "the carry completes after recovery.",
    ({"kind": "disconnect", "arm": "right", "channel": "rtde", "mode": "fin"},),
    stop_and_recover("right", {"rtde_link", "stale"}, dict(left=HOLD, right=HOLD), kind="disconnect"),
    tags=("network",)))

register(Scenario(
    "controller_restart_left",
    "The left arm's controller restarts (ports away for 2 s, then a freshly booted arm): both arms stop. "
    "The recovery waits for the RTDE link and for states newer than the fault, powers the booted arm up, "
    "sends the program again, and the carry completes. (The restarted arm's trace clock starts again, so "
    "only the healthy arm's stop is timed.)",
    ({"kind": "controller_restart", "arm": "left", "delay": 2.0},),
    (o.fault_reported("left", {"rtde_link", "stale", "control_link", "program", "command"}),
     o.both_stopped_within(STOP_MS, arms=("right",), decel=dict(right=HOLD)), o.task_completed(min_recoveries=1),
     o.relative_pose_error(REL_MM, REL_DEG, realtime=REL_REALTIME), o.within_limits(), o.commands_continuous(),
     o.no_collision(),
     o.stream_no_gap("right"), o.fault_injected("controller_restart")),
    recover_timeout=20.0, tags=("controller",)))

register(Scenario(
    "clock_drift_right",
    "The right arm's controller clock drifts +10 % (100000 ppm) from mid-carry on: the state sync must "
    "follow the drifting clock (a fixed host-to-controller offset would call the states 200 ms stale "
    "within 2 s of the 2.5 s under drift); the carry runs undisturbed, the relative pose kept (the physics "
    "paired by cell cycle).",
    ({"kind": "clock_drift", "arm": "right", "ppm": 100000.0},),
    (o.fault_injected("clock_drift"), o.no_fault(), o.task_completed(),
     o.relative_pose_error(REL_MM, REL_DEG, realtime=REL_REALTIME), o.within_limits(), o.commands_continuous(),
     o.no_collision(), o.stream_no_gap("left")),
    tcp_speed=0.1, tags=("clock",)))

register(Scenario(
    "speed_slider_right",
    "The right arm's speed slider goes to 25 % for 1 s mid-carry: the right arm runs its motion at a quarter "
    "of its pace; the controller runs the trajectory of both arms at the slower arm's speed (slider x scaling, "
    "one time axis), so the relative pose holds.",
    ({"kind": "speed_slider", "arm": "right", "fraction": 0.25, "duration": 1.0},),
    # The loop follows the reported speed at once, but the arm slowed in the cycle before its state
    # said so: lockstep 1.636 mm / 0.180 deg (the controller's known one-cycle lag on the slider).
    undisturbed("speed_slider", rel_mm=1.7, rel_deg=0.2),
    tags=("controller",)))

register(Scenario(
    "runtime_exception_left",
    "A runtime exception stops the left arm's robot program mid-carry: the right arm is held, the program "
    "restarted, the carry completes.",
    ({"kind": "runtime_exception", "arm": "left"},),
    stop_and_recover("left", {"program", "control_link"}, dict(left=ENDED, right=HOLD), kind="runtime_exception"),
    tags=("controller",)))

register(Scenario(
    "collision_between_arms",
    "The task drives the right TCP through the left one (a bad plan): the contact is detected (C153 on "
    "the primary interface), the arm stops, the controller holds the other arm and reports the fault "
    "(no recovery: the task is a single joint move).",
    (),
    # Arms in contact are no braking: the stopped arm's hold is re-latched where the contact pushes
    # it every cycle (it relaxes instead of clamping). Lockstep: stopped 62-72 ms after the news.
    (o.collision_detected(), o.fault_reported("*", {"protective_stop"}),
     o.both_stopped_within(STOP_MS, lockstep_ms=80.0), o.within_limits()),
    task="collide", tags=("safety",)))


# -- obstacles (issue #7): a box pushed into the carry's path, the depth sensor on ------------------
# The carry is 0.7 m (left TCP y -0.45 -> 0.25): the conflict zone of a box under the path (box +
# 0.15 m safety on both sides) is ~0.35 m long, and a detour needs room for its ramps before and
# after it. The box is 0.14 x 0.14 x 0.2 m: at the goal the upper arms' inner capsules are 0.32 m
# either side of the middle, within the safety distance of a 0.2 m wide box (no detour could then
# return to the goal). It rests on the plate under the path, 0.22 m below the held object (clear),
# and is pushed up 0.1 m into it mid-carry (0.08 m inside the safety distance).
BOX = {"name": "box", "shape": "box", "size": [0.07, 0.07, 0.1], "pos": [0.0, -0.1, 0.1], "kinematic": True}
PUSH_UP = {"name": "box", "waypoints": [{"t": 0.1, "pos": [0.0, -0.1, 0.2]}]}
HELD_R = 0.03  # m: the carried object, a capsule between the TCPs (controller side only)
CLEARANCE = 0.10  # m the arms keep from the box in the physics (the controller plans for 0.15 + 0.01)
# mm, deg: relative pose over the carry runs, detours and stops along the path included; lockstep
# box push 0.382 mm / 0.097 deg (UR10 0.323 / 0.079), wall 0.408 mm / 0.104 deg (UR10 0.319 / 0.080)
OBSTACLE_MM, OBSTACLE_DEG = 0.5, 0.12


def obstacle_oracles(*, stops: tuple[int, int] = (0, 0), detours: int = 1) -> tuple[o.Oracle, ...]:
    out = [so.detoured(("local", "global"), detours)] if detours else []
    return (*out, so.obstacle_stops(*stops), o.no_fault(), o.task_completed(),
            o.relative_pose_error(OBSTACLE_MM, OBSTACLE_DEG, stopped=True, realtime=REL_REALTIME), o.within_limits(),
            o.commands_continuous(),
            o.no_collision(), so.min_clearance("box", CLEARANCE, HELD_R), o.stream_no_gap("left"),
            o.stream_no_gap("right"))


for name, model in (("obstacle_box_push", "ur10e"), ("obstacle_box_push_cb3", "ur10")):
    register(Scenario(
        name,
        f"A box on the plate under a 0.7 m carry ({model}) is pushed 0.1 m up into its path mid-carry; the depth "
        "sensor streams clouds, the controller maps them, finds the conflict ahead and splices a local detour "
        "(the held object lifted over the box) into the running carry: no stop, the relative pose kept, the "
        "box never touched, the goal reached.",
        (), obstacle_oracles(), model=model, length=0.7, trigger=0.1, emulator_args=("--depth-sensor",),
        objects=(BOX,), pushes=(PUSH_UP,), obstacles={"held_radius": HELD_R}, tags=("obstacles",)))

# The stricter variant: a wall lowered into the path (0.14 x 0.14 x 0.6 m, from above the arms
# down to 0.1 m over the plate) that no local detour can pass (over it: 0.44 m of lift, beyond
# the 0.4 m the replanner allows), taken away again 2 s later. The arms stop along the path (or
# take a global detour), wait, re-plan from rest and finish.
WALL = {"name": "box", "shape": "box", "size": [0.07, 0.07, 0.3], "pos": [0.0, -0.1, 1.05], "kinematic": True}
WALL_DOWN_UP = {"name": "box", "waypoints": [{"t": 0.15, "pos": [0.0, -0.1, 0.4]}, {"t": 2.0, "pos": [0.0, -0.1, 0.4]},
                                             {"t": 2.15, "pos": [0.0, -0.1, 1.05]}]}
for name, model in (("obstacle_wall", "ur10e"), ("obstacle_wall_cb3", "ur10")):
    register(Scenario(
        name,
        f"A wall lowered into the path of a 0.7 m carry ({model}) mid-carry, taken away 2 s later: no local "
        "detour passes it; the arms stop along the path keeping the relative pose (or take a global detour), "
        "wait while the path is blocked, re-plan from rest when it clears and finish, never touching it.",
        (), (so.stopped_or_global(), o.no_fault(), o.task_completed(),
             o.relative_pose_error(OBSTACLE_MM, OBSTACLE_DEG, stopped=True, realtime=REL_REALTIME), o.within_limits(),
             o.commands_continuous(), o.no_collision(), so.min_clearance("box", CLEARANCE, HELD_R),
             o.stream_no_gap("left"), o.stream_no_gap("right")),
        model=model, length=0.7, trigger=0.1, emulator_args=("--depth-sensor",), objects=(WALL,),
        pushes=(WALL_DOWN_UP,), obstacles={"held_radius": HELD_R}, tags=("obstacles",)))
