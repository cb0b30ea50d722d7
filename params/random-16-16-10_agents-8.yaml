# random-16-16-10-seed0: 8 robots; written by `llm-nar make-params --seed 0`
/**:
  ros__parameters:
    map_rows: ['......@.........', '.........@...@..', '...........@@...', '...@@........@..', '...@............',
      '.........@......', '...@@.......@...', '......@....@....', '.......@..@.....', '....@...........', '................',
      '.....@..@.......', '...............@', '.........@......', .@.............., '@..@.....@......']
    cell_size: 0.5
    map_origin: [0.0, 0.0]
    robots: [limo1, limo2, limo3, limo4, limo5, limo6, limo7, limo8]
    starts: [13, 10, 13, 5, 10, 15, 0, 7, 9, 12, 8, 15, 3, 15, 14, 5]
    goals: [9, 7, 1, 8, 2, 11, 3, 13, 13, 5, 14, 8, 9, 6, 14, 4]
    t_max: 0
    fleet_id: ''
    geofence_margin: 0.0
    pose_topics: per_robot
    mode: episode
    execution: lockstep
    use_sim_time: false
/**/kinematic_sim:
  ros__parameters: {rate_hz: 50.0, time_constant: 0.15, max_speed: 0.5, max_accel: 1.0, max_yaw_rate: 1.0, noise_std: 0.0,
    cmd_timeout: 0.3, speedup: 1.0, seed: 0}
/**/mocap:
  ros__parameters: {rate_hz: 100.0, noise_std: 0.002, latency_s: 0.01, dropout_prob: 0.02, seed: 0, source: sim}
/**/grid_state:
  ros__parameters: {settle_dist: 0.05, settle_speed: 0.03, settle_time: 0.2, collision_dist: 0.2, step_timeout_s: 20.0,
    check_rate_hz: 50.0, max_pose_age_s: 0.5, action_timeout_s: 60.0, start_timeout_s: 10.0, stop_on_collision: true,
    node_lease_s: 1.0, lost_grace_s: 15.0}
/**/dispatcher:
  ros__parameters: {max_speed: 0.3, max_accel: 0.8, arrival_tol: 0.02, k_p: 2.0, control_rate_hz: 50.0, stale_timeout_s: 0.4,
    node_lease_s: 1.0}
/**/expert:
  ros__parameters: {time_limit_s: 5.0}
/**/gnn_nar:
  ros__parameters: {acting: shielded, seed: 0, threads: 1, drive: false}
/**/llm_prompter:
  ros__parameters: {backend: embedded, model_path: '', adapter: '', base_url: '', model: '', api_key_env: OPENAI_API_KEY,
    timeout_s: 10.0, rounds_per_session: 5, invalid_rounds: 3, theta: onehot, transcript_dir: '', threads: 1, seed: 0,
    decoding: constrained, dtype: auto, prompt: auto,
    unstick: 0}
/**/fusion:
  ros__parameters: {mode: llm_nar, acting: shielded, timing: realtime, llm_max_age_steps: 2, step_budget_s: 0.5,
    llm_timeout_s: 12.0, nar_timeout_s: 3.0, seed: 0, threads: 1}
