# The Pour skill on the bowl: the Panda holding a ladle with 30 pasta pieces, the
# table, a round bowl and the RGBD camera. The bowl's yaw is not drawn: a round bowl
# has none, and its frame O keeps x along the world's x (lfd_drake/sim/pour.py).
base: box1.scenario.yaml
# SAP's "similar" approximation of Hunt-Crossley contact: the pasta's piles of
# spheres simulate twice as fast as with "sap" and pour the same (measured:
# docs/experiments/pour.md).
plant_config:
  discrete_contact_approximation: similar
directives:
- add_directives:
    file: package://lfd_drake/panda.dmd.yaml
- add_directives:
    file: package://lfd_drake/table.dmd.yaml
- add_directives:
    file: package://lfd_drake/ladle.dmd.yaml
- add_directives:
    file: package://lfd_drake/bowl.dmd.yaml
robot:
  # The cameras render the Panda at 1000 triangles a mesh, Meshcat at 4000
  # (a third less CPU a frame; the PCAE features move less than by another
  # depth-noise draw, docs/performance.md).
  camera_max_faces: 1000
  # The fingers rest on the ladle's 12 mm handle.
  initial_gripper_width: 0.012
objects:
- name: bowl
  kind: container
  base_body: base
  outcome_joint: ""
  contents: pasta
  interior_radius: 0.10
  interior_height: 0.09
  x_range: [0.48, 0.54]
  y_range: [-0.04, 0.04]
  yaw_range_deg: [0.0, 0.0]
pieces:
  model_instance: pasta
  cup_body: ladle::ladle
