# The Panda, the table, sqr1 and a Kinect-like RGBD camera beside the table.
# Load with lfd_drake.sim.scenario.LoadScenario(filename=...); see docs/architecture.md.
random_seed: 0
plant_config:
  time_step: 0.004
  contact_model: point
  discrete_contact_approximation: sap
directives:
- add_directives:
    file: package://lfd_drake/panda.dmd.yaml
- add_directives:
    file: package://lfd_drake/table.dmd.yaml
- add_directives:
    file: package://lfd_drake/sqr1.dmd.yaml
objects:
- name: sqr1
  kind: hinged_lid
  base_body: base
  outcome_joint: lid_hinge
  initial_opening: 0.0
  x_range: [0.48, 0.52]
  y_range: [-0.04, 0.04]
  yaw_range_deg: [82.0, 98.0]
cameras:
  camera:
    name: camera
    width: 640
    height: 480
    focal: !FovDegrees { y: 45.0 }
    clipping_near: 0.1
    clipping_far: 5.0
    z_near: 0.1
    z_far: 5.0
    # Beside the table (-y), perpendicular to the robot's +x, looking down at
    # the objects from about 1.3 m, 53 deg below horizontal.
    X_PB:
      translation: [0.5, -0.80, 1.15]
      rotation: !Rpy { deg: [-143.216, 0.0, 0.0] }
    renderer_name: vtk
    renderer_class: RenderEngineVtk
    background: { rgba: [0.85, 0.88, 0.92, 1.0] }
    fps: 10.0
    rgb: true
    depth: true
    label: true
depth_noise:
  enabled: true
# Where perception looks: sqr1 over its pose range with the lid's whole swing (box1's region,
# which holds it with 5 cm to spare). `crop: true`
# (`--crop-cameras`) renders only the window where it appears.
perception_region:
  lower: [0.25, -0.25, 0.0]
  upper: [0.75, 0.30, 0.45]
robot:
  # The cameras render the Panda at 1000 triangles a mesh, Meshcat at 4000
  # (a third less CPU a frame; the PCAE features move less than by another
  # depth-noise draw, docs/performance.md).
  camera_max_faces: 1000
