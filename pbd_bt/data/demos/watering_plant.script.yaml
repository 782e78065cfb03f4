# The paper's "watering plant" demonstration (scene sim_scenes/plant_watering.yaml):
# the right hand picks the watering can up by its handle, waters the plant and puts the can
# back where it was. Render it with
#   pbd-bt render-demo plant_watering --script pbd_bt/data/demos/watering_plant.script.yaml -o watering_plant.mp4
format: pbd_bt.demo_script/1
scene: plant_watering
fps: 15
speed: 0.65           # m/s, the hand's mean speed along a motion
steps:
  - {action: pick, object: watering_can, hand: right}
  - {action: pour, object: watering_can, target: plant, tilt_deg: 90, duration_s: 2.2}
  - {action: place, object: watering_can}
