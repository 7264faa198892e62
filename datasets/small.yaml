# A small dataset for trying the pipeline end to end (minutes, not an hour):
# 4+4 demos for every object x skill x mode. Build it with
#
#   lfd-drake dataset build datasets/small.yaml --out data/small --jobs 2
seed: 0
sets:
- {object: box1, skill: close, mode: keyframe, positives: 4, near_misses: 4}
- {object: box1, skill: open, mode: keyframe, positives: 4, near_misses: 4}
- {object: box2, skill: close, mode: keyframe, positives: 4, near_misses: 4}
- {object: box2, skill: open, mode: keyframe, positives: 4, near_misses: 4}
- {object: box1, skill: close, mode: continuous, positives: 4, near_misses: 4}
- {object: box1, skill: open, mode: continuous, positives: 4, near_misses: 4}
- {object: box2, skill: close, mode: continuous, positives: 4, near_misses: 4}
- {object: box2, skill: open, mode: continuous, positives: 4, near_misses: 4}
