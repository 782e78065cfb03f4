# pbd-bt behaviour tree: locate_and_return
# objects: blue_cup, pot
format: pbd_bt.tree/1
name: locate_and_return
description: 'Output ports: locate writes where the blue cup stands, grasp writes the grasp it used; after pouring, the cup goes back to the located pose.'
scene: kitchen
objects:
  blue_cup: BlueCup
  pot: Pot
root:
  name: pour_and_return
  sequence:
  - name: locate_cup
    skill: locate
    params:
      object: blue_cup
      pose: '{cup_start}'
  - name: grasp_cup
    skill: grasp
    params:
      object: blue_cup
      grasp_pose: '{cup_grasp}'
  - name: pour_cup
    skill: pour
    params:
      object: blue_cup
      target: pot
  - name: return_cup
    skill: place
    params:
      object: blue_cup
      location: pose
      pose: '{cup_start}'
