# The Pour skill on oct1: as oct1.scenario.yaml with its lid open on its stop and its
# hinge turned to the far side, and the Panda holding the ladle with 30 pasta pieces
# (see bowl.scenario.yaml). Inside is the inner octagon's inscribed circle (radius
# 0.10 m) below the rim.
base: oct1.scenario.yaml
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
    file: package://lfd_drake/oct1.dmd.yaml
robot:
  # The cameras render the Panda at 1000 triangles a mesh, Meshcat at 4000
  # (a third less CPU a frame; the PCAE features move less than by another
  # depth-noise draw, docs/performance.md).
  camera_max_faces: 1000
  initial_gripper_width: 0.012
objects:
- name: oct1
  kind: container
  base_body: base
  outcome_joint: lid_hinge
  initial_opening: 2.0
  contents: pasta
  interior_radius: 0.10
  interior_height: 0.135
  x_range: [0.48, 0.52]
  y_range: [-0.04, 0.04]
  # The hinge (O's +x) away from the robot, so the open lid is clear of the hand.
  yaw_range_deg: [-8.0, 8.0]
pieces:
  model_instance: pasta
  cup_body: ladle::ladle
