# run 20261224-110945_mechanics_lockstep_square: written by continuum_control.bringup; start a node with
#   ros2 run continuum_control NAME --ros-args --params-file params.yaml
/**/plant:
  ros__parameters:
    rate: 100.0
    timing: lockstep
    measurement_timeout: 0.5
    backbone_length: 0.28
    task_space: planar
    tendon_angles:
    - 180.0
    - 0.0
    plant: mechanics
    tau0:
    - 1.65
    - 1.65
    - 1.65
    surrogate_kx: 20.0
    surrogate_ky: 25.0
    plant_stiffness:
    - 90.0
    - 400.0
    - 400.0
    tendon_offset: 0.005
    bending_stiffness: 0.002945
    axial_stiffness: 47000.0
    tendon_stiffness: 50000.0
    stage_stiffness: 15.0
    disks: 20
    disk_mass: 0.001
    disk_radius: 0.008
    torsional_stiffness: 0.0022
    bending_damping: 0.0004
    servo_stiffness: 50000.0
    servo_damping: 0.0
    servo_time_constant: 0.002
    stage_mass: 0.05
    gravity: false
    gravity_direction:
    - 0.0
    - 0.0
    - -1.0
    sim_timestep: 0.001
    tip_noise: 5.0e-05
    tension_noise: 0.0
    delay_steps: 0
    backlash: 0.0
    wall_enabled: false
    wall_point:
    - 0.06
    - 0.0
    wall_normal:
    - -1.0
    - 0.0
    gain_step_time: -1.0
    gain_step_factor: 1.0
    seed: 0
    hw_command_topic: /forward_position_controller/commands
    hw_joint_states_topic: /joint_states
    hw_tracker_topic: /tracker/pose
    hw_tension_topic: ''
    hw_joint_names: ''
    hw_position_scale: 1.0
    hw_effort_scale: 1.0
    tracker_translation:
    - 0.0
    - 0.0
    - 0.0
    tracker_rotation:
    - 0.0
    - 0.0
    - 0.0
    - 1.0
    tip_offset:
    - 0.0
    - 0.0
    - 0.0
    tracker_frame: ''
    hw_sample_age: 0.0
    max_age: 0.05
    actuator_step_max:
    - 0.01
    - 0.002
    - 0.002
    shape_period: 10
    travel_min:
    - -0.1
    - -0.02
    - -0.02
    travel_max:
    - 0.1
    - 0.02
    - 0.02
    task_frame: task
    wait_for_nodes:
    - recorder
    - trajectory
    - jacobian_estimator
    - controller
    - bringup
    run_id: 20261224-110945_mechanics_lockstep_square-11dda6bb
/**/trajectory:
  ros__parameters:
    rate: 100.0
    timing: lockstep
    max_steps: 0
    backbone_length: 0.28
    task_space: planar
    path: square
    path_size: 0.08
    path_center:
    - 0.0
    - 0.0
    path_rotation:
    - 0.0
    - 0.0
    - 0.0
    path_tilt: 30.0
    helix_pitch: 0.02
    ref_spacing: 0.0005
    laps: 1.0
    task_frame: task
    jacobian_init: probe
    probe_delta:
    - 0.0005
    - 2.0e-05
    - 2.0e-05
    probe_samples: 5
    probe_settle: 0
    run_id: 20261224-110945_mechanics_lockstep_square-11dda6bb
/**/controller:
  ros__parameters:
    rate: 100.0
    timing: lockstep
    measurement_timeout: 0.5
    lockstep_wait: true
    max_steps: 0
    backbone_length: 0.28
    task_space: planar
    tendon_angles:
    - 180.0
    - 0.0
    tau0:
    - 1.65
    - 1.65
    - 1.65
    surrogate_kx: 20.0
    surrogate_ky: 25.0
    path: square
    path_size: 0.08
    path_center:
    - 0.0
    - 0.0
    path_rotation:
    - 0.0
    - 0.0
    - 0.0
    path_tilt: 30.0
    helix_pitch: 0.02
    ref_spacing: 0.0005
    laps: 1.0
    tau_min: 0.3
    tau_max: 3.0
    s_max: 0.001
    lambda_x: 1.0
    lambda_t: 0.01
    lambda_y: 0.01
    dy_max:
    - 0.001
    - 0.001
    - 0.001
    dy_min:
    - -0.001
    - -0.001
    - -0.001
    travel_min:
    - -0.1
    - -0.02
    - -0.02
    travel_max:
    - 0.1
    - 0.02
    - 0.02
    stiffness:
    - 90.0
    - 400.0
    - 400.0
    estimate_stiffness: true
    occlusion_max: 0.0
    require_enable: false
    task_frame: task
    jacobian_init: probe
    probe_delta:
    - 0.0005
    - 2.0e-05
    - 2.0e-05
    probe_samples: 5
    probe_settle: 0
    probe_samples_noisy: 40
    probe_noise_samples: 20
    probe_max_delay: 10
    probe_growth: 2.0
    probe_delta_max:
    - 0.01
    - 0.002
    - 0.002
    measurement_delay: -1
    tension_margin: 3.0
    qp_eps: 1.0e-06
    qp_max_iter: 4000
    jacobian_max_age: 1.0
    workspace_factor: 4.0
    tip_jump_max: 0.25
    tension_sensor_min: -0.5
    tension_sensor_max: 100.0
    jacobian_gain_max: 1000.0
    jacobian_cond_max: 1000000.0
    stiffness_gain_max: 100000000.0
    model_scale_factor: 10.0
    run_id: 20261224-110945_mechanics_lockstep_square-11dda6bb
/**/jacobian_estimator:
  ros__parameters:
    rate: 100.0
    timing: lockstep
    backbone_length: 0.28
    task_space: planar
    tendon_angles:
    - 180.0
    - 0.0
    tau0:
    - 1.65
    - 1.65
    - 1.65
    surrogate_kx: 20.0
    surrogate_ky: 25.0
    stiffness:
    - 90.0
    - 400.0
    - 400.0
    estimate_stiffness: true
    task_frame: task
    jacobian_init: probe
    probe_delta:
    - 0.0005
    - 2.0e-05
    - 2.0e-05
    measurement_delay: -1
    workspace_factor: 4.0
    tip_jump_max: 0.25
    tension_sensor_min: -0.5
    tension_sensor_max: 100.0
    jacobian_gain_max: 1000.0
    jacobian_cond_max: 1000000.0
    stiffness_gain_max: 100000000.0
    model_scale_factor: 10.0
    alpha_j: 0.15
    dj_max: 0.035
    noise_floor: 1.0e-05
    alpha_k: 0.15
    dk_max: 0.035
    stiffness_noise_floor: 0.001
    matrix_period: 1.0
    run_id: 20261224-110945_mechanics_lockstep_square-11dda6bb
/**/recorder:
  ros__parameters:
    rate: 100.0
    timing: lockstep
    measurement_timeout: 0.5
    lockstep_wait: true
    max_steps: 0
    backbone_length: 0.28
    task_space: planar
    tendon_angles:
    - 180.0
    - 0.0
    plant: mechanics
    tau0:
    - 1.65
    - 1.65
    - 1.65
    surrogate_kx: 20.0
    surrogate_ky: 25.0
    plant_stiffness:
    - 90.0
    - 400.0
    - 400.0
    tendon_offset: 0.005
    bending_stiffness: 0.002945
    axial_stiffness: 47000.0
    tendon_stiffness: 50000.0
    stage_stiffness: 15.0
    disks: 20
    disk_mass: 0.001
    disk_radius: 0.008
    torsional_stiffness: 0.0022
    bending_damping: 0.0004
    servo_stiffness: 50000.0
    servo_damping: 0.0
    servo_time_constant: 0.002
    stage_mass: 0.05
    gravity: false
    gravity_direction:
    - 0.0
    - 0.0
    - -1.0
    sim_timestep: 0.001
    tip_noise: 5.0e-05
    tension_noise: 0.0
    delay_steps: 0
    backlash: 0.0
    wall_enabled: false
    wall_point:
    - 0.06
    - 0.0
    wall_normal:
    - -1.0
    - 0.0
    gain_step_time: -1.0
    gain_step_factor: 1.0
    seed: 0
    hw_command_topic: /forward_position_controller/commands
    hw_joint_states_topic: /joint_states
    hw_tracker_topic: /tracker/pose
    hw_tension_topic: ''
    hw_joint_names: ''
    hw_position_scale: 1.0
    hw_effort_scale: 1.0
    tracker_translation:
    - 0.0
    - 0.0
    - 0.0
    tracker_rotation:
    - 0.0
    - 0.0
    - 0.0
    - 1.0
    tip_offset:
    - 0.0
    - 0.0
    - 0.0
    tracker_frame: ''
    hw_sample_age: 0.0
    max_age: 0.05
    actuator_step_max:
    - 0.01
    - 0.002
    - 0.002
    shape_period: 10
    path: square
    path_size: 0.08
    path_center:
    - 0.0
    - 0.0
    path_rotation:
    - 0.0
    - 0.0
    - 0.0
    path_tilt: 30.0
    helix_pitch: 0.02
    ref_spacing: 0.0005
    laps: 1.0
    tau_min: 0.3
    tau_max: 3.0
    s_max: 0.001
    lambda_x: 1.0
    lambda_t: 0.01
    lambda_y: 0.01
    dy_max:
    - 0.001
    - 0.001
    - 0.001
    dy_min:
    - -0.001
    - -0.001
    - -0.001
    travel_min:
    - -0.1
    - -0.02
    - -0.02
    travel_max:
    - 0.1
    - 0.02
    - 0.02
    stiffness:
    - 90.0
    - 400.0
    - 400.0
    estimate_stiffness: true
    occlusion_max: 0.0
    require_enable: false
    task_frame: task
    jacobian_init: probe
    probe_delta:
    - 0.0005
    - 2.0e-05
    - 2.0e-05
    probe_samples: 5
    probe_settle: 0
    probe_samples_noisy: 40
    probe_noise_samples: 20
    probe_max_delay: 10
    probe_growth: 2.0
    probe_delta_max:
    - 0.01
    - 0.002
    - 0.002
    measurement_delay: -1
    tension_margin: 3.0
    qp_eps: 1.0e-06
    qp_max_iter: 4000
    jacobian_max_age: 1.0
    workspace_factor: 4.0
    tip_jump_max: 0.25
    tension_sensor_min: -0.5
    tension_sensor_max: 100.0
    jacobian_gain_max: 1000.0
    jacobian_cond_max: 1000000.0
    stiffness_gain_max: 100000000.0
    model_scale_factor: 10.0
    alpha_j: 0.15
    dj_max: 0.035
    noise_floor: 1.0e-05
    alpha_k: 0.15
    dk_max: 0.035
    stiffness_noise_floor: 0.001
    matrix_period: 1.0
    output_dir: /tmp/tmp8ovsk21m
    run_name: 20261224-110945_mechanics_lockstep_square
