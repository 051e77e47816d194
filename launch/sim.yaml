# The simulated search pipeline as separate processes (docs/pipeline.md has the graph).
#   egoseek launch sim record:=run.mcap episodes:=3
#   egoseek launch sim character:=fetch policy:=random episodes:=1 video:=run.mp4
#   egoseek launch sim head:=dynamixel port:=/dev/ttyUSB0      # hardware in the loop
#   egoseek launch sim foxglove:=true                           # watch it in Foxglove: ws://localhost:8765
# The launch ends (exit 0) when the replanner has run its episodes; any other core node that
# exits ends it too (exit 1 if it failed).
description: >-
  the simulated pipeline: camera, policy, replanner, motion and head (sim or dynamixel) as
  processes, plus a recorder (record:=PATH), an offscreen viewer (video:=PATH) and a Foxglove
  server (foxglove:=true)
arguments:
  - {name: character, default: biped, choices: [fetch, biped, pfnn], description: the motion generator}
  - {name: pfnn_weights, default: "", description: "folder of the PFNN weights (character:=pfnn)"}
  - {name: head, default: sim, choices: [sim, dynamixel], description: the head driver}
  - {name: port, default: "", description: "dynamixel: the servos' serial port (default: the rig config's)"}
  - {name: baud, default: 0, description: "dynamixel: the baud rate (0: the rig config's)"}
  - {name: config, default: "", description: "dynamixel: rig YAML (default: the packaged hardware/rig.yaml)"}
  - {name: on_shutdown, default: "", description: "dynamixel: hold | limp (default: the rig config's)"}
  - {name: policy, default: search, description: "search (the shipped policy; default: the same) | PATH to a policy.pt | planner-clone | random | noisy"}
  - {name: episodes, default: 3, description: "episodes to run, then the launch ends (0: run until Ctrl-C)"}
  - {name: max_steps, default: 100, description: steps after which an episode times out}
  - {name: T, default: 10, description: plan horizon (abstract steps)}
  - {name: M, default: 3, description: executed steps per plan (replanning every M)}
  - {name: method, default: ours, choices: [ours, 1-step], description: "replanning (ours) or the 1-step baseline"}
  - {name: one_step_horizon, default: 5, description: "method:=1-step: steps of the straight line executed per action"}
  - {name: sidesteps, default: auto, choices: [auto, "yes", "no"], description: "plans may step sideways (auto: unless the character cannot, as fetch)"}
  - {name: stuck_cycles, default: 3, description: "cycles that asked the body to move and left it in place before the policy is told it is blocked (0: never)"}
  - {name: rate, default: 10.0, description: "executed steps per second (motion poses and head commands; 0: as fast as it goes)"}
  - {name: scene_seed, default: 0, description: procedural home seed}
  - {name: scene_path, default: "", description: "a mesh file (.glb/.obj/.ply) instead of the generated home"}
  - {name: seed, default: 0, description: the first episode's seed (target placement and start)}
  - {name: body_radius, default: 0.28, description: "body radius (m) for collision-free starts and collision counting; 0.28 fits every character (fetch's base, the widest body_radius)"}
  - {name: placement, default: no-cabinets, choices: [no-cabinets, everywhere], description: where the target may be}
  - {name: camera_rate, default: 0.0, description: "extra camera frames per second besides one per pose (0: one per pose)"}
  - {name: record, default: "", description: "record every topic to this MCAP file (empty: no recording)"}
  - {name: overwrite, default: false, description: replace an existing record file}
  - {name: video, default: "", description: "write a third-person + first-person video here (.mp4; empty: no viewer)"}
  - {name: summary, default: "", description: "the viewer's summary picture (.png; empty: beside the video)"}
  - {name: viewer_fps, default: 5.0, description: "frames per second the viewer renders (it drops frames, never queues them)"}
  - {name: foxglove, default: false, description: "serve the run to Foxglove (docs/foxglove.md)"}
  - {name: foxglove_port, default: 8765, description: "foxglove:=true: the WebSocket server's port"}
  - {name: foxglove_host, default: 127.0.0.1, description: "foxglove:=true: the address to bind (0.0.0.0: every interface)"}
nodes:
  # The recorder starts first, so that it subscribes before the first episode begins. It is
  # required: a log that cannot be written (the file exists, a bad folder) stops the launch at
  # once rather than after a run nobody recorded.
  - name: recorder
    node: recorder
    if_set: $(arg record)
    required: true
    params: {path: $(arg record), overwrite: $(arg overwrite), flush_interval: 0.5}
  # The Foxglove bridge: required, so that a port in use stops the launch at once.
  - name: foxglove
    node: foxglove_bridge
    if: $(arg foxglove)
    required: true
    params: {port: $(arg foxglove_port), host: $(arg foxglove_host)}
  - name: viewer
    node: viewer
    params:
      video: $(arg video)
      summary: $(arg summary)
      fps: $(arg viewer_fps)
      scene_seed: $(arg scene_seed)
      scene_path: $(arg scene_path)
  - name: head
    node: head
    required: true
    params:
      driver: $(arg head)
      port: $(arg port)
      baud: $(arg baud)
      config: $(arg config)
      on_shutdown: $(arg on_shutdown)
  - name: camera
    node: camera
    required: true
    params:
      scene_seed: $(arg scene_seed)
      scene_path: $(arg scene_path)
      seed: $(arg seed)
      placement: $(arg placement)
      body_radius: $(arg body_radius)
      rate: $(arg camera_rate)
      max_steps: $(arg max_steps)
  - name: policy
    node: policy
    required: true
    params: {policy: $(arg policy), stream: false, seed: $(arg seed)}  # the replanner calls policy/act
  - name: motion
    node: motion
    required: true
    params:  # the scene: pfnn keeps its footprint out of the camera's furniture
      character: $(arg character)
      pfnn_weights: $(arg pfnn_weights)
      rate: $(arg rate)
      scene_seed: $(arg scene_seed)
      scene_path: $(arg scene_path)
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
      max_steps: 1000000    # a safety stop only: the camera's max_steps ends the episodes
      wait_for: viewer/ready  # the first episode starts once the viewer can draw it
