# The workstation's half of a two-machine graph: the search policy and the replanner, joining
# the hub that rig-robot.yaml runs on the robot (so: --no-hub). Optional: a recorder, an
# offscreen viewer and a Foxglove server (foxglove:=true), here where the disk and the cores
# are. docs/security.md has the set-up:
#   station$ egoseek launch rig-station --hub tcp://ROBOT_IP:7400 --keys ~/.egoseek/keys --no-hub episodes:=3
# The launch ends (exit 0) once the replanner has run its episodes. character and the scene
# must be the robot's.
description: >-
  workstation side of a two-machine graph: policy and replanner (plus recorder, viewer and
  Foxglove server when asked), joining the robot's hub (--no-hub)
arguments:
  - {name: character, default: biped, choices: [fetch, biped, pfnn], description: "the robot's motion generator"}
  - {name: policy, default: search, description: "search (the shipped policy; default: the same) | PATH to a policy.pt | planner-clone | random | noisy"}
  - {name: episodes, default: 3, description: "episodes to run, then the launch ends (0: run until Ctrl-C)"}
  - {name: T, default: 10, description: plan horizon (abstract steps)}
  - {name: M, default: 3, description: executed steps per plan (replanning every M)}
  - {name: method, default: ours, choices: [ours, 1-step], description: "replanning (ours) or the 1-step baseline"}
  - {name: one_step_horizon, default: 5, description: "method:=1-step: steps of the straight line executed per action"}
  - {name: sidesteps, default: auto, choices: [auto, "yes", "no"], description: "plans may step sideways (auto: unless the character cannot)"}
  - {name: stuck_cycles, default: 3, description: "cycles that left the body in place before the policy is told it is blocked (0: never)"}
  - {name: rate, default: 10.0, description: "executed steps per second (head commands; the robot's motion rate)"}
  - {name: scene_seed, default: 0, description: "the robot's procedural home seed"}
  - {name: scene_path, default: "", description: "the robot's mesh file, if it uses one"}
  - {name: seed, default: 0, description: the policy's seed (random and noisy baselines)}
  - {name: record, default: "", description: "record every topic to this MCAP file (empty: no recording)"}
  - {name: overwrite, default: false, description: replace an existing record file}
  - {name: video, default: "", description: "write a third-person + first-person video here (.mp4; empty: no viewer)"}
  - {name: viewer_fps, default: 5.0, description: "frames per second the viewer renders"}
  - {name: foxglove, default: false, description: "serve the run to Foxglove on this machine (docs/foxglove.md)"}
  - {name: foxglove_port, default: 8765, description: "foxglove:=true: the WebSocket server's port"}
  - {name: foxglove_host, default: 127.0.0.1, description: "foxglove:=true: the address to bind (0.0.0.0: every interface)"}
nodes:
  - name: foxglove
    node: foxglove_bridge
    if: $(arg foxglove)
    required: true
    params: {port: $(arg foxglove_port), host: $(arg foxglove_host)}
  - name: recorder
    node: recorder
    if_set: $(arg record)
    required: true
    params: {path: $(arg record), overwrite: $(arg overwrite), flush_interval: 0.5}
  - name: viewer
    node: viewer
    if_set: $(arg video)
    params:
      video: $(arg video)
      fps: $(arg viewer_fps)
      scene_seed: $(arg scene_seed)
      scene_path: $(arg scene_path)
  - name: policy
    node: policy
    required: true
    params: {policy: $(arg policy), stream: false, seed: $(arg seed)}  # the replanner calls policy/act
  - name: replanner
    node: replanner
    required: true          # it exits 0 after `episodes` episodes, which ends the launch
    params:
      character: $(arg character)
      scene_seed: $(arg scene_seed)
      scene_path: $(arg scene_path)
      T: $(arg T)
      M: $(arg M)
      method: $(arg method)
      one_step_horizon: $(arg one_step_horizon)
      sidesteps: $(arg sidesteps)
      stuck_cycles: $(arg stuck_cycles)
      episodes: $(arg episodes)
      rate: $(arg rate)
      max_steps: 1000000    # a safety stop only: the robot camera's max_steps ends the episodes
