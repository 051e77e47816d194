# Hardware in the loop: the simulated search pipeline (sim.yaml) with the Dynamixel pan-tilt head.
# The camera renders from the angles the servos *report* (head/state), not from the commands.
#   egoseek launch rig port:=/dev/ttyUSB0 baud:=1000000                 # the whole pipeline
#   egoseek launch rig port:=/dev/pts/3      # no rig: the pty `egoseek servo-emulator` printed
#   egoseek launch rig pipeline:=false port:=/dev/ttyUSB0               # only the head and the camera
#   egoseek launch rig port:=/dev/ttyUSB0 foxglove:=true                # watch it in Foxglove
# docs/hardware.md explains the rig, its calibration and the faults.
description: >-
  the simulated pipeline with the Dynamixel head (head:=dynamixel, port:=, baud:=), so the camera
  renders from the servo-reported angles; pipeline:=false runs only the head and the camera
arguments:
  - {name: port, default: /dev/ttyUSB0, description: the servos' serial port (or an emulator's pty)}
  - {name: baud, default: 1000000, description: the servos' baud rate}
  - {name: config, default: "", description: "rig YAML (default: the packaged hardware/rig.yaml)"}
  - {name: on_shutdown, default: "", description: "hold | limp (default: the rig YAML's)"}
  - {name: head, default: dynamixel, choices: [dynamixel, sim], description: which head driver}
  - {name: pipeline, default: true, description: "the whole search pipeline (false: head + camera only)"}
  - {name: episodes, default: 3, description: "episodes to run, then the launch ends (0: until Ctrl-C)"}
  - {name: max_steps, default: 100, description: steps after which an episode times out}
  - {name: character, default: biped, choices: [fetch, biped, pfnn], description: the motion generator}
  - {name: policy, default: search, description: "search (the shipped policy; default: the same) | PATH to a policy.pt | planner-clone | random | noisy"}
  - {name: scene_seed, default: 0, description: procedural home seed}
  - {name: seed, default: 0, description: the first episode's seed}
  - {name: record, default: "", description: "record every topic to this MCAP file (empty: no recording)"}
  - {name: video, default: "", description: "write a video here (.mp4; empty: no viewer)"}
  - {name: camera_rate, default: 10.0, description: "camera frames per second (pipeline:=false only)"}
  - {name: foxglove, default: false, description: "serve the run to Foxglove (docs/foxglove.md)"}
  - {name: foxglove_port, default: 8765, description: "foxglove:=true: the WebSocket server's port"}
  - {name: foxglove_host, default: 127.0.0.1, description: "foxglove:=true: the address to bind (0.0.0.0: every interface)"}
include:
  - file: sim.yaml
    if: $(arg pipeline)
    arguments:
      head: $(arg head)
      port: $(arg port)
      baud: $(arg baud)
      config: $(arg config)
      on_shutdown: $(arg on_shutdown)
      episodes: $(arg episodes)
      max_steps: $(arg max_steps)
      character: $(arg character)
      policy: $(arg policy)
      scene_seed: $(arg scene_seed)
      seed: $(arg seed)
      record: $(arg record)
      video: $(arg video)
      foxglove: $(arg foxglove)
      foxglove_port: $(arg foxglove_port)
      foxglove_host: $(arg foxglove_host)
nodes:
  - name: head
    node: head
    unless: $(arg pipeline)
    required: true
    params:
      driver: $(arg head)
      port: $(arg port)
      baud: $(arg baud)
      config: $(arg config)
      on_shutdown: $(arg on_shutdown)
  - name: camera
    node: camera
    unless: $(arg pipeline)
    respawn: true
    params: {scene_seed: $(arg scene_seed), rate: $(arg camera_rate)}
  - name: foxglove
    node: foxglove_bridge
    if: $(arg foxglove)
    unless: $(arg pipeline)
    required: true
    params: {port: $(arg foxglove_port), host: $(arg foxglove_host)}
