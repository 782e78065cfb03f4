# pbd-bt behaviour tree: prepare_meal
# objects: blue_cup, yellow_cup, mug, spaghetti, pot, bowl
format: pbd_bt.tree/1
name: prepare_meal
description: 'The paper''s ''prepare meal'' scenario: pour water from the blue cup into the pot, pour the spaghetti into the pot, pour the sauce from the yellow cup into the bowl; every container goes back where it was. The mug is a distractor (and a substitute for the cups).'
scene: kitchen
objects:
  blue_cup: BlueCup
  yellow_cup: YellowCup
  mug: Mug
  spaghetti: Spaghetti
  pot: Pot
  bowl: Bowl
root:
  name: prepare_meal_steps
  provenance:
    activity: prepare_meal
    note: hand-written example; trees compiled from a demonstration carry source and frames
  sequence:
  - name: pour_water_into_pot
    subtree: transfer
    remap:
      container: blue_cup
      destination: pot
    provenance:
      activity: transfer
      action_index: 0
      substitutions:
      - port: container
        original: cup_1
        chosen: blue_cup
        reason: the demonstrated cup is not in the scene; blue_cup affords pick and pour
  - name: add_spaghetti
    subtree: transfer
    remap:
      container: spaghetti
      destination: pot
    provenance:
      activity: transfer
      action_index: 3
  - name: pour_sauce_into_bowl
    subtree: transfer
    remap:
      container: yellow_cup
      destination: bowl
    provenance:
      activity: transfer
      action_index: 6
subtrees:
  transfer:
    name: transfer_steps
    sequence:
    - name: fetch_container
      num_failures: 3
      retry:
        name: grasp_container
        skill: grasp
        params:
          object: '{container}'
    - name: pour_within_limit
      seconds: 30.0
      timeout:
        name: pour_container
        skill: pour
        params:
          object: '{container}'
          target: '{destination}'
    - name: put_container_back
      skill: place
      params:
        object: '{container}'
        location: original
