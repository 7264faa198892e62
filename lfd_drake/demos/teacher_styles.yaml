# The named teacher styles (people) of the simulated dataset, loaded by
# lfd_drake.demos.styles.LoadTeacherStyles into TeacherStyle dataclasses.
#
# Each key is a style's name; each field is a TeacherStyle field (a field left out
# keeps the dataclass default). Ranges are [low, high], drawn uniformly per
# demonstration; durations scale with `speed` (above 1 is slower); lengths in
# metres, angles in radians unless named `_deg`.

careful:
  description: slow and steady, centred on the tab, marks many keyframes
  speed: [1.2, 1.5]
  pitch_deg: [22.0, 30.0]
  press: [0.005, 0.008]
  along_open: [0.98, 1.0]
  along_close: [0.7, 0.8]
  lateral: [-0.01, 0.01]
  sweep_to_open: [1.75, 1.9]
  sweep_to_close: [1.1, 1.3]
  standoff: [1.0, 1.3]
  approach_height: [0.0, 0.03]
  pause: [0.3, 0.6]
  sweep_points: [6, 8]
  jitter: 0.001
  keyframe_dwell: [0.4, 0.6]
  sweep_keyframes: [2, 3]
  marks_approach: true
  marks_retreat: true
  drawer_open_to: [0.10, 0.12]
  drawer_close_to: [-0.004, -0.002]
  pour_tilt: [2.0, 2.2]
  pour_clearance: [0.04, 0.06]
  pour_aim: [0.0, 0.008]

quick:
  description: fast, few waypoints and few keyframes, barely pauses
  speed: [0.5, 0.7]
  pitch_deg: [20.0, 35.0]
  press: [0.004, 0.009]
  along_open: [0.96, 1.0]
  along_close: [0.6, 0.85]
  lateral: [-0.02, 0.02]
  sweep_to_open: [1.65, 1.85]
  sweep_to_close: [1.2, 1.45]
  standoff: [0.9, 1.1]
  approach_height: [0.0, 0.02]
  pause: [0.1, 0.2]
  sweep_points: [4, 5]
  jitter: 0.002
  keyframe_dwell: [0.15, 0.25]
  sweep_keyframes: [1, 1]
  marks_approach: false
  end_hold: 0.6
  drawer_open_to: [0.09, 0.12]
  drawer_close_to: [-0.006, 0.0]
  pour_tilt: [1.9, 2.3]
  pour_clearance: [0.05, 0.08]
  pour_aim: [0.0, 0.015]

sloppy:
  description: imprecise contact, wobbly approach, a few mm of hand jitter
  speed: [0.8, 1.2]
  pitch_deg: [15.0, 38.0]
  press: [0.003, 0.011]
  along_open: [0.95, 1.02]
  along_close: [0.55, 0.9]
  lateral: [-0.03, 0.03]
  sweep_to_open: [1.65, 1.95]
  sweep_to_close: [1.0, 1.45]
  standoff: [0.8, 1.5]
  approach_height: [0.0, 0.05]
  pause: [0.0, 0.4]
  sweep_points: [4, 7]
  hesitation_prob: 0.3
  hesitation: [0.2, 0.6]
  jitter: 0.004
  extra_waypoints: [1, 3]
  keyframe_dwell: [0.2, 0.5]
  sweep_keyframes: [1, 2]
  marks_approach: false
  drawer_open_to: [0.09, 0.125]
  drawer_close_to: [-0.008, 0.0]
  pour_tilt: [1.85, 2.3]
  pour_clearance: [0.04, 0.09]
  pour_aim: [0.0, 0.025]

hesitant:
  description: slow, long pauses at contact and mid-sweep
  speed: [1.1, 1.6]
  pitch_deg: [20.0, 30.0]
  press: [0.004, 0.008]
  along_open: [0.97, 1.0]
  along_close: [0.65, 0.85]
  lateral: [-0.015, 0.015]
  sweep_to_open: [1.7, 1.9]
  sweep_to_close: [1.1, 1.35]
  standoff: [1.1, 1.5]
  approach_height: [0.01, 0.04]
  pause: [0.6, 1.2]
  sweep_points: [6, 8]
  hesitation_prob: 0.8
  hesitation: [0.4, 1.0]
  jitter: 0.002
  extra_waypoints: [1, 2]
  keyframe_dwell: [0.5, 0.9]
  sweep_keyframes: [2, 3]
  marks_approach: true
  drawer_open_to: [0.095, 0.115]
  drawer_close_to: [-0.005, -0.001]
  pour_tilt: [1.9, 2.1]
  pour_clearance: [0.04, 0.07]
  pour_aim: [0.0, 0.012]
