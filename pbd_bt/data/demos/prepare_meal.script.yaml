# The paper's "prepare meal" demonstration (scene sim_scenes/kitchen.yaml): water from the blue
# cup into the pot, spaghetti into the pot, sauce from the yellow cup into the bowl; every
# container goes back where it was; the mug stays where it is (a distractor). Render it with
#   pbd-bt render-demo kitchen --script pbd_bt/data/demos/prepare_meal.script.yaml -o prepare_meal.mp4
format: pbd_bt.demo_script/1
scene: kitchen
fps: 15
speed: 0.6             # m/s, the hand's mean speed along a motion
steps:
  - {action: pick, object: blue_cup, hand: right}
  - {action: pour, object: blue_cup, target: pot, tilt_deg: 90, duration_s: 2.5}
  - {action: place, object: blue_cup}
  - {action: pick, object: spaghetti, hand: right}
  - {action: pour, object: spaghetti, target: pot, tilt_deg: 90, duration_s: 2.5}
  - {action: place, object: spaghetti}
  - {action: pick, object: yellow_cup, hand: left}
  - {action: pour, object: yellow_cup, target: bowl, tilt_deg: 90, duration_s: 2.5}
  - {action: place, object: yellow_cup}
