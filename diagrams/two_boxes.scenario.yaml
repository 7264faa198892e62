# Both boxes on the table: box1 in front of the robot, box2 beyond it, so
# segmentation has a distractor. Camera as in box1.scenario.yaml.
random_seed: 0
directives:
- add_directives:
    file: package://lfd_drake/panda.dmd.yaml
- add_directives:
    file: package://lfd_drake/table.dmd.yaml
- add_directives:
    file: package://lfd_drake/box1.dmd.yaml
- add_directives:
    file: package://lfd_drake/box2.dmd.yaml
objects:
- name: box1
  x_range: [0.48, 0.52]
  y_range: [-0.04, 0.0]
  yaw_range_deg: [82.0, 98.0]
- name: box2
  initial_opening: 1.0
  x_range: [0.84, 0.88]
  y_range: [-0.02, 0.02]
  yaw_range_deg: [80.0, 100.0]
cameras:
  camera:
    name: camera
    focal: !FovDegrees { y: 45.0 }
    z_near: 0.1
    z_far: 5.0
    X_PB:
      translation: [0.5, -0.80, 1.15]
      rotation: !Rpy { deg: [-143.216, 0.0, 0.0] }
    renderer_name: vtk
    renderer_class: RenderEngineVtk
    fps: 10.0
    depth: true
    label: true
robot:
  # The cameras render the Panda at 1000 triangles a mesh, Meshcat at 4000
  # (a third less CPU a frame; the PCAE features move less than by another
  # depth-noise draw, docs/performance.md).
  camera_max_faces: 1000
