format: pbd_bt.scene/1
name: kitchen
description: |
  Prepare a meal (the paper's "prepare meal" scenario; tree: trees/prepare_meal.yaml).
  Task: pour the water of blue_cup into pot, pour the spaghetti into pot, pour the sauce of
  yellow_cup into bowl; every container goes back where it was. The mug is a distractor (and a
  substitute for the cups).
  Objects: pot (with two side handles) and bowl (passive, accept pouring); blue_cup (water),
  yellow_cup (sauce), spaghetti (an open box of spaghetti particles), mug (empty).
  Randomisation (per seed): every object's position ±2 cm in x and y, yaw ±10 degrees.
  Success (each pour): at least 60 % of the source's particles end inside the target.
physics:
  timestep: 0.008333
build:
  table: {size: [1.4, 1.2], friction: 0.8, colour: wood}
  robot: {model: panda, base: [-0.615, 0.0]}
  camera: {eye: [0.55, -0.95, 0.8], target: [-0.02, 0.0, 0.08], fov_deg: 58}
  objects:
    pot:
      class: Pot
      shape: pot
      size: {radius: 0.09, height: 0.10}
      mass: 1.2
      friction: 0.9
      colour: steel
    bowl:
      class: Bowl
      shape: bowl
      size: {radius: 0.08, height: 0.06}
      mass: 0.5
      friction: 0.9
      colour: [0.95, 0.9, 0.75]
    blue_cup:
      class: BlueCup
      shape: cup
      size: {radius: 0.033, height: 0.10}
      mass: 0.15
      friction: 0.9
      colour: blue
      contents: {kind: water, count: 20, radius: 0.007}
    yellow_cup:
      class: YellowCup
      shape: cup
      size: {radius: 0.033, height: 0.10}
      mass: 0.15
      friction: 0.9
      colour: yellow
      contents: {kind: sauce, count: 20, radius: 0.007}
    spaghetti:
      class: Spaghetti
      shape: box_container
      size: {x: 0.06, y: 0.10, z: 0.16}
      mass: 0.15
      friction: 0.9
      colour: [0.85, 0.3, 0.2]
      contents: {kind: spaghetti, count: 30, radius: 0.008}
    mug:
      class: Mug
      shape: mug
      size: {radius: 0.04, height: 0.095, handle: 0.03}
      mass: 0.3
      friction: 0.9
      colour: white
init:
  # Objects sit on arcs around the robot with free corridors for the hand (20 cm wide) and the
  # forearm: nothing stands between the robot and an object it has to grasp.
  objects:
    pot: {position: [0.10, 0.0], randomise: {xy: 0.02, yaw_deg: 10}}
    bowl: {position: [0.02, 0.30], randomise: {xy: 0.02}}
    blue_cup: {position: [-0.34, -0.38], randomise: {xy: 0.02, yaw_deg: 10}}
    yellow_cup: {position: [-0.34, 0.34], randomise: {xy: 0.02, yaw_deg: 10}}
    spaghetti: {position: [0.0, -0.36], yaw_deg: 60, randomise: {xy: 0.02, yaw_deg: 10}}
    mug: {position: [-0.12, 0.48], randomise: {xy: 0.02, yaw_deg: 10}}
