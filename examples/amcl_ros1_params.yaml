# ROS 1 amcl's parameters at their defaults (ros-planning/navigation, amcl_node.cpp: the values
# the node runs with when the launch file sets nothing), as a ROS 1 user's amcl YAML has them
# (loaded with <rosparam file=... ns="amcl"/>). `lmplace localize --amcl-params
# examples/amcl_ros1_params.yaml` and `amcl_params = "..."` in a study spec read it: ROS 1's key
# names are mapped to nav2's (docs/localization.md, "AMCL parameter files"); keys lmplace does
# not use are listed in one warning line.
amcl:
  # the motion model: "diff" (ROS 1's default, the old model whose noise is the variance
  # expression used as the standard deviation), "omni", "diff-corrected", "omni-corrected"
  odom_model_type: diff
  odom_alpha1: 0.2
  odom_alpha2: 0.2
  odom_alpha3: 0.2
  odom_alpha4: 0.2
  odom_alpha5: 0.2
  laser_model_type: likelihood_field
  laser_z_hit: 0.95
  laser_z_short: 0.1
  laser_z_max: 0.05
  laser_z_rand: 0.05
  laser_sigma_hit: 0.2
  laser_lambda_short: 0.1
  laser_likelihood_max_dist: 2.0
  laser_max_beams: 30
  laser_min_range: -1.0
  laser_max_range: -1.0
  min_particles: 100
  max_particles: 5000
  kld_err: 0.01
  kld_z: 0.99
  update_min_d: 0.2
  update_min_a: 0.5235987755982988   # pi / 6
  resample_interval: 2
  recovery_alpha_slow: 0.001
  recovery_alpha_fast: 0.1
  transform_tolerance: 0.1
  gui_publish_rate: -1.0
  save_pose_rate: 0.5
  use_map_topic: false
  first_map_only: false
  do_beamskip: false
  beam_skip_distance: 0.5
  beam_skip_threshold: 0.3
  beam_skip_error_threshold: 0.9
  odom_frame_id: odom
  base_frame_id: base_link
  global_frame_id: map
  tf_broadcast: true
