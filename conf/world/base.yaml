# Settings shared by every world preset; the presets (tiny, small, paper) override sizes and counts.
name: base
scenes: {small: 1, medium: 1, large: 1}   # scenes per size class (< 20, 20-80, > 80 m^2)
test_fraction: 0.25                       # share of the scenes held out as test scenes (spread over sizes)
val_scenes: 3                             # validation scenes beyond `scenes`, drawn as the train scenes (val/)
episodes_per_scene: {small: 150, medium: 180, large: 200}
test_pairs_per_scene: 10                  # fixed start/goal pairs per test scene for evaluation
layout:
  area: {small: [10.0, 19.0], medium: [25.0, 75.0], large: [85.0, 150.0]}   # footprint m^2
  aspect: [1.0, 1.8]
  max_room_area: 18.0        # rooms are split until they are at most this large, m^2
  min_room_side: 2.2         # metres
  corridor_min_area: 80.0    # footprints at least this large get a corridor, m^2
  corridor_width: [1.3, 1.8]
  door_width: [0.85, 1.0]    # clear opening, metres (>= 0.8)
  extra_door_prob: 0.3       # doors beyond those that connect every room
  wall_thickness: 0.12
  wall_height: 2.6
  door_height: 2.1
furniture:
  per_m2: 0.15               # expected pieces per m^2 of room (corridors a third)
  kinds: {box: 1.0, cabinet: 1.0, table: 0.8, chair: 1.2}
  door_clearance: 0.9        # metres kept free on both sides of every door
  chairs_per_table: [0, 4]
  decor_per_room: [1, 3]     # framed pictures on the walls
  attempts: 30
maps:
  resolution: 0.01           # metres per pixel (the official maps)
  margin: 0.5                # metres of map around the footprint
  obstacle_band: [0.15, 1.70]  # geometry between these heights is an obstacle (the paper)
episodes:
  robot_radius: 0.18         # metres; the traversability map is dilated by it
  min_start_goal_distance: 3.0
  frame_spacing: 0.045       # metres per frame
  heading_offset: 6          # frames: r_i = p_{i+6} - p_i
  planning_cell: 0.05        # metres; A* grid
  smooth: true               # shortcut the grid path where the straight line stays free
  max_tries: 200
  clearance: 0.1             # metres beyond the radius kept from obstacles where the passage allows (paper: 0)
  clearance_weight: 4.0      # extra cost of a cell with no spare clearance, per metre of path
  recovery_per_episode: 3    # off-path episodes per training episode (paper: 0): a pose beside the path
  recovery_offset: 0.3       #   up to this many metres sideways,
  recovery_yaw: 90.0         #   turned up to this many degrees away from the path,
  recovery_frames: 48        #   and the expert's way back from there, this many frames long
  route_recovery_per_episode: 3   # off-path episodes where following the floor plan leads (paper: 0): a pose on
  route_recovery_look: 0.6        #   the floor-plan route this close before furniture blocks it, the expert's way on
camera:
  height: 0.85               # metres
  fov: 45.0                  # degrees: the paper's 45; the authors' code renders 90
  resolution: 512            # square images
  near: 0.05
  far: 30.0
