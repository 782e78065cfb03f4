# pbd-bt behaviour tree: watering_plant
# objects: watering_can, plant
format: pbd_bt.tree/1
name: watering_plant
description: 'The paper''s ''watering plant'' scenario: grasp the watering can, pour its water into the plant, put the can back where it was.'
scene: plant_watering
objects:
  watering_can: WateringCan
  plant: Plant
blackboard:
  watering_tilt: 110.0
root:
  name: water_plant
  provenance:
    activity: watering_plant
    note: hand-written example; trees compiled from a demonstration carry source and frames
  sequence:
  - name: grasp_can
    num_failures: 3
    retry:
      name: grasp_watering_can
      skill: grasp
      params:
        object: watering_can
        hand: right
      provenance:
        action: pick
        action_index: 0
        constraints: [C1, C3, C5, C7, C9]
  - name: pour_within_limit
    seconds: 30.0
    timeout:
      name: pour_into_plant
      skill: pour
      params:
        object: watering_can
        target: plant
        tilt_angle: '{watering_tilt}'
        duration: 2.0
      provenance:
        action: pour
        action_index: 1
        constraints: [C1, C2, C3, C4, C5, C9, C10, C12]
  - name: place_watering_can_back
    skill: place
    params:
      object: watering_can
      location: original
    provenance:
      action: place
      action_index: 2
      constraints: [C1, C3, C6, C11]
