# The rollout protocol of the paper (FACTS 1); fields of flona.evaluation.protocol.RolloutProtocol.
executed_steps: 16          # H_a: waypoints executed of the H_p = 32 predicted
substeps: 5                 # collision-checked sub-steps per waypoint
turn_angle: 45.0            # degrees per recovery turn
turn_direction: clockwise   # as seen on the floor-plan image (y down): yaw increases
max_turns: 8                # still blocked after these turns ends the episode
max_path_length: 100.0      # metres; a longer trajectory fails
max_replans: null           # no re-plan budget in the paper
max_stalled_plans: 10       # not in the paper: ends episodes that stopped moving (deterministic planners stuck at an obstacle)
stall_distance: 0.01        # metres a plan must move the agent not to count as stalled
stop_distance: 0.25         # the episode ends once the goal is closer (<= the smallest tau_d, so every tau_d is measurable)
collision_check: contact    # the robot's cylinder against the scene geometry in pybullet
robot_radius: 0.18
robot_height: 0.85
look_ahead: 0.27            # logged heading point: 6 frames of 0.045 m ahead
