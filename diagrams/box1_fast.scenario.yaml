# box1 for fast rollouts: the camera at 320x240 instead of 640x480 and the
# Panda's visual meshes at 1000 instead of 4000 triangles each. A frame then
# costs about half the CPU (rendering, depth noise, segmentation), and a rollout
# runs faster than real time on one core (docs/performance.md). Demonstrations, goal
# models and rollouts must all see the same camera: record and train with this
# file too, e.g.
#   python scenarios/open_box.py --scenario diagrams/box1_fast.scenario.yaml
base: box1.scenario.yaml
cameras:
  camera:
    width: 320
    height: 240
robot:
  visual_max_faces: 1000
