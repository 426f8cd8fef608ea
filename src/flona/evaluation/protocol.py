"""How a rollout runs: plan execution, collision recovery and the limits that end an episode.

The paper's values are the defaults; ``conf/rollout/official.yaml`` switches to the authors' code
(FACTS 2). Distances in metres, angles in degrees.

Turn direction. "Clockwise" is clockwise as seen on the floor-plan image, which shows x to the right
and y *down*: from +x (right) a clockwise turn goes towards +y (down), so in the world frame
(yaw = atan2(dy, dx)) a clockwise turn *increases* yaw. Because the image has y down it is the mirror
of a view from above of the z-up simulator: seen from above, the same turn is counter-clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass

TURN_DIRECTIONS = ("clockwise", "random")
COLLISION_CHECKS = ("contact", "traversability")


@dataclass(frozen=True)
class RolloutProtocol:
    executed_steps: int = 16  # waypoints of each plan executed before re-planning (paper 16, code 20)
    substeps: int = 5  # each waypoint is reached in this many straight sub-steps, each collision-checked
    turn_angle: float = 45.0  # degrees per recovery turn
    turn_direction: str = "clockwise"  # clockwise (paper; see the module doc) | random (code: one draw per collision)
    max_turns: int = 8  # recovery turns after one collision; still blocked after them ends the episode
    max_path_length: float | None = 100.0  # metres; longer ends the episode ("path_limit"); None: no limit
    max_replans: int | None = None  # plans after the first; more ends the episode ("replan_limit"); code: 90
    max_stalled_plans: int | None = 10  # consecutive plans moving < stall_distance end it ("stuck"); None: off
    stall_distance: float = 0.01  # metres a plan must move the agent not to count as stalled
    stop_distance: float = 0.25  # the episode ends ("reached") once the goal is closer than this (strict <)
    collision_check: str = "contact"  # contact: the robot cylinder touches scene geometry in pybullet;
    #                                   traversability: the sub-step lands on an obstacle pixel (code)
    robot_radius: float = 0.18  # metres, the cylinder of the contact check
    robot_height: float = 0.85  # metres
    look_ahead: float = 0.27  # metres: logged (hx, hy) lies this far ahead along the heading (6 x 0.045)

    def __post_init__(self):
        if self.executed_steps < 1 or self.substeps < 1:
            raise ValueError(f"rollout: executed_steps and substeps must be >= 1, "
                             f"got {self.executed_steps} and {self.substeps}")
        if not 0.0 < self.turn_angle < 360.0:
            raise ValueError(f"rollout.turn_angle must lie in (0, 360) degrees, got {self.turn_angle}")
        if self.turn_direction not in TURN_DIRECTIONS:
            raise ValueError(f"rollout.turn_direction must be one of {TURN_DIRECTIONS}, got {self.turn_direction!r}")
        if self.collision_check not in COLLISION_CHECKS:
            raise ValueError(f"rollout.collision_check must be one of {COLLISION_CHECKS}, "
                             f"got {self.collision_check!r}")
        if self.max_turns < 0:
            raise ValueError(f"rollout.max_turns must be >= 0, got {self.max_turns}")
        if self.max_path_length is not None and self.max_path_length <= 0:
            raise ValueError(f"rollout.max_path_length must be positive or null, got {self.max_path_length}")
        for name in ("max_replans", "max_stalled_plans"):
            value = getattr(self, name)
            if value is not None and value < (0 if name == "max_replans" else 1):
                raise ValueError(f"rollout.{name} must be {'>= 0' if name == 'max_replans' else '>= 1'} "
                                 f"or null, got {value}")
        if self.max_replans is None and self.max_stalled_plans is None:
            raise ValueError("rollout: set max_replans or max_stalled_plans; with neither, an agent that "
                             "stands still never ends its episode")
        for name in ("stop_distance", "robot_radius", "robot_height", "look_ahead", "stall_distance"):
            if getattr(self, name) <= 0:
                raise ValueError(f"rollout.{name} must be positive, got {getattr(self, name)}")
