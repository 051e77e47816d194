# The robot's half of a two-machine graph: the hub, the head (the Dynamixel servos, or
# head:=sim), the depth camera and the motion generator. The workstation runs rig-station.yaml
# (the search policy and the replanner) against this hub. Over tcp every process needs the
# machine's CURVE keys (egoseek keys --help; docs/security.md has the whole set-up):
#   robot$   egoseek launch rig-robot --hub tcp://ROBOT_IP:7400 --keys ~/.egoseek/keys port:=/dev/ttyUSB0
#   station$ egoseek launch rig-station --hub tcp://ROBOT_IP:7400 --keys ~/.egoseek/keys --no-hub
# The robot's graph runs until Ctrl-C; each station launch runs its episodes against it. Both
# sides must name the same character and scene (scene_seed or scene_path).
description: >-
  robot side of a two-machine graph: hub, head (dynamixel or sim), camera, motion; the
  workstation joins with rig-station.yaml (--no-hub)
arguments:
  - {name: head, default: dynamixel, choices: [dynamixel, sim], description: which head driver}
  - {name: port, default: "", description: "dynamixel: the servos' serial port (default: the rig config's)"}
  - {name: baud, default: 0, description: "dynamixel: the baud rate (0: the rig config's)"}
  - {name: config, default: "", description: "dynamixel: rig YAML (default: the packaged hardware/rig.yaml)"}
  - {name: on_shutdown, default: "", description: "dynamixel: hold | limp (default: the rig config's)"}
  - {name: character, default: biped, choices: [fetch, biped, pfnn], description: the motion generator (the station's must match)}
  - {name: pfnn_weights, default: "", description: "folder of the PFNN weights (character:=pfnn)"}
  - {name: rate, default: 10.0, description: "executed steps per second (motion poses; 0: as fast as it goes)"}
  - {name: scene_seed, default: 0, description: procedural home seed (the station's must match)}
  - {name: scene_path, default: "", description: "a mesh file (.glb/.obj/.ply) instead of the generated home"}
  - {name: seed, default: 0, description: the first episode's seed (target placement and start)}
  - {name: placement, default: no-cabinets, choices: [no-cabinets, everywhere], description: where the target may be}
  - {name: body_radius, default: 0.28, description: "body radius (m) for collision-free starts and collision counting"}
  - {name: max_steps, default: 100, description: steps after which an episode times out}
  - {name: camera_rate, default: 0.0, description: "extra camera frames per second besides one per pose"}
nodes:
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
  - name: motion
    node: motion
    required: true
    params:  # the scene: pfnn keeps its footprint out of the camera's furniture
      character: $(arg character)
      pfnn_weights: $(arg pfnn_weights)
      rate: $(arg rate)
      scene_seed: $(arg scene_seed)
      scene_path: $(arg scene_path)
