format: pbd_bt.scene/1
name: plant_watering
description: |
  Water the plant (the paper's "watering plant" scenario).
  Task: grasp watering_can, pour its water into plant, place watering_can back where it was.
  Objects: a potted plant (passive, accepts pouring), a watering can with 60 water particles
  (grasped at its handle), a mug with 24 water particles (a substitute for the can).
  Randomisation (per seed): every object's position ±2-3 cm in x and y, yaw ±10-15 degrees.
  Success (pour): at least 60 % of the can's particles end inside the plant's pot.
physics:
  timestep: 0.008333
build:
  table: {size: [1.4, 1.2], friction: 0.8, colour: wood}
  robot: {model: panda, base: [-0.615, 0.0]}
  camera: {eye: [0.55, -0.95, 0.75], target: [0.0, 0.0, 0.1], fov_deg: 55}
  objects:
    plant:
      class: Plant
      shape: plant
      size: {radius: 0.07, height: 0.09, soil: 0.03, stem: 0.05}
      mass: 1.5
      friction: 0.9
      colour: terracotta
    watering_can:
      class: WateringCan
      shape: watering_can
      size: {radius: 0.05, height: 0.15, handle: 0.035}
      mass: 0.35
      friction: 0.9
      colour: [0.15, 0.55, 0.3]
      contents: {kind: water, count: 60, radius: 0.008}
    mug:
      class: Mug
      shape: mug
      size: {radius: 0.04, height: 0.095, handle: 0.03}
      mass: 0.3
      friction: 0.9
      colour: white
      contents: {kind: water, count: 24, radius: 0.008}
init:
  objects:
    plant: {position: [0.12, -0.15], randomise: {xy: 0.02}}
    watering_can: {position: [0.02, 0.17], yaw_deg: 0, randomise: {xy: 0.02, yaw_deg: 12}}
    # The mug (the can's substitute) stands far enough from the base for the elbow, handle
    # toward the robot.
    mug: {position: [-0.10, -0.25], yaw_deg: -26, randomise: {xy: 0.02, yaw_deg: 12}}
