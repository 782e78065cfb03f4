format: pbd_bt.scene/1
name: kit_cooking
description: |
  The objects of the KIT Bimanual Actions "cooking" development recordings, with the instance
  names the recordings use (bottle_1, bowl_1, whisk_1, cup_1, cereals_1).
  Task (as demonstrated): pour cereals_1 and bottle_1 (milk) into bowl_1, stir with whisk_1;
  cup_1 holds water. Every object can be grasped (the whisk from above, at its handle).
  The bottle (20 cm, a conical shoulder, a 3.6 cm neck) holds milk as 6 mm spheres: the neck is
  three of them wide (8 mm ones, barely two, jam in it like gravel in a funnel).
  Randomisation (per seed): every object's position ±2 cm in x and y, yaw ±10 degrees.
  Success (each pour): at least 60 % of the source's particles end inside the target.
physics:
  timestep: 0.008333
build:
  table: {size: [1.4, 1.2], friction: 0.8, colour: wood}
  robot: {model: panda, base: [-0.615, 0.0]}
  camera: {eye: [0.55, -0.95, 0.8], target: [-0.02, 0.0, 0.08], fov_deg: 58}
  objects:
    bowl_1:
      class: Bowl
      shape: bowl
      size: {radius: 0.085, height: 0.065}
      mass: 0.5
      friction: 0.9
      colour: white
    bottle_1:
      class: Bottle
      shape: bottle
      size: {radius: 0.034, height: 0.20, neck_radius: 0.024, neck: 0.035}
      mass: 0.2
      friction: 0.9
      colour: [0.6, 0.85, 0.95]
      contents: {kind: milk, count: 30, radius: 0.006}
    cereals_1:
      class: Cereals
      shape: box_container
      size: {x: 0.06, y: 0.14, z: 0.20}
      mass: 0.2
      friction: 0.9
      colour: [0.9, 0.7, 0.2]
      contents: {kind: cereals, count: 40, radius: 0.008}
    cup_1:
      class: Cup
      shape: cup
      size: {radius: 0.033, height: 0.10}
      mass: 0.15
      friction: 0.9
      colour: red
      contents: {kind: water, count: 20, radius: 0.007}
    whisk_1:
      class: Whisk
      shape: whisk
      size: {length: 0.26, handle_radius: 0.011, head_radius: 0.028, head_length: 0.11}
      mass: 0.12
      friction: 0.9
      colour: steel
init:
  objects:
    bowl_1: {position: [0.10, 0.0], randomise: {xy: 0.02}}
    bottle_1: {position: [-0.18, -0.22], randomise: {xy: 0.02, yaw_deg: 10}}
    cereals_1: {position: [0.05, -0.30], yaw_deg: 90, randomise: {xy: 0.02, yaw_deg: 10}}
    cup_1: {position: [-0.20, 0.20], randomise: {xy: 0.02, yaw_deg: 10}}
    whisk_1: {position: [0.05, 0.30], yaw_deg: 0, randomise: {xy: 0.02, yaw_deg: 10}}
