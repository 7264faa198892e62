# box1 with the camera at 320x240 instead of 640x480: each frame costs about
# half the CPU (rendering, depth noise, segmentation), so rollouts run faster
# than real time on one core (README, "Speed"). Demonstrations, goal models and
# rollouts must all use the same camera: record and train with this file too
# (e.g. `python scenarios/open_box.py --scenario diagrams/box1_fast.scenario.yaml`).
base: box1.scenario.yaml
cameras:
  camera:
    width: 320
    height: 240
