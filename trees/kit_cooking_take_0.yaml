# pbd-bt behaviour tree: kit_cooking_take_0
# objects: bowl_1, bottle_1, whisk_1
format: pbd_bt.tree/1
name: kit_cooking_take_0
description: 'compiled from ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0: pick whisk_1, pick bottel_1, pour bottel_1->bowl_1, place bottel_1, place whisk_1'
scene: kit_cooking
objects:
  bowl_1: Bowl
  bottle_1: Bottle
  whisk_1: Whisk
root:
  name: kit_cooking_take_0_main
  provenance:
    source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
  sequence:
  - name: grasp_whisk_1_retry
    num_failures: 3
    retry:
      name: grasp_whisk_1
      skill: grasp
      params:
        object: whisk_1
      provenance:
        source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
        action: pick
        action_index: 0
        frames: [67, 79]
        confidence: 1.0
        constraints: [C1, C3, C5, C7, C9]
  - name: place_whisk_1_retry
    num_failures: 3
    retry:
      name: place_whisk_1_or_recover
      selector:
      - name: place_whisk_1
        skill: place
        params:
          object: whisk_1
          location: original
        provenance:
          source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
          action: place
          action_index: 4
          frames: [484, 529]
          confidence: 1.0
          constraints: [C1, C3, not C9, C6, C8, C11]
      - name: place_whisk_1_regrasp
        provenance:
          note: 'recovery: grasp the object again, then redo the step'
        sequence:
        - name: regrasp_place_whisk_1
          skill: grasp
          params:
            object: whisk_1
          provenance:
            note: 'recovery: grasp the object again, then redo the step'
        - name: place_whisk_1_again
          skill: place
          params:
            object: whisk_1
            location: original
          provenance:
            source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
            action: place
            action_index: 4
            frames: [484, 529]
            confidence: 1.0
            constraints: [C1, C3, not C9, C6, C8, C11]
  - name: grasp_bottle_1_retry
    num_failures: 3
    retry:
      name: grasp_bottle_1
      skill: grasp
      params:
        object: bottle_1
      provenance:
        source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
        action: pick
        action_index: 1
        frames: [176, 262]
        confidence: 1.0
        constraints: [C1, C3, C5, C7, C9]
  - name: pour_bottle_1_bowl_1_retry
    num_failures: 3
    retry:
      name: pour_bottle_1_bowl_1_or_recover
      selector:
      - name: pour_bottle_1_bowl_1
        skill: pour
        params:
          object: bottle_1
          target: bowl_1
        provenance:
          source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
          action: pour
          action_index: 2
          frames: [263, 371]
          confidence: 1.0
          constraints: [C1, C3, C2, C4, C9, C12, C10]
      - name: pour_bottle_1_bowl_1_regrasp
        provenance:
          note: 'recovery: grasp the object again, then redo the step'
        sequence:
        - name: regrasp_pour_bottle_1_bowl_1
          skill: grasp
          params:
            object: bottle_1
          provenance:
            note: 'recovery: grasp the object again, then redo the step'
        - name: pour_bottle_1_bowl_1_again
          skill: pour
          params:
            object: bottle_1
            target: bowl_1
          provenance:
            source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
            action: pour
            action_index: 2
            frames: [263, 371]
            confidence: 1.0
            constraints: [C1, C3, C2, C4, C9, C12, C10]
  - name: place_bottle_1_retry
    num_failures: 3
    retry:
      name: place_bottle_1_or_recover
      selector:
      - name: place_bottle_1
        skill: place
        params:
          object: bottle_1
          location: original
        provenance:
          source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
          action: place
          action_index: 3
          frames: [372, 459]
          confidence: 1.0
          constraints: [C1, C3, not C9, C6, C8, C11]
      - name: place_bottle_1_regrasp
        provenance:
          note: 'recovery: grasp the object again, then redo the step'
        sequence:
        - name: regrasp_place_bottle_1
          skill: grasp
          params:
            object: bottle_1
          provenance:
            note: 'recovery: grasp the object again, then redo the step'
        - name: place_bottle_1_again
          skill: place
          params:
            object: bottle_1
            location: original
          provenance:
            source: ../shared/data/kit_bimacs_zed/subject_2/task_1_k_cooking/take_0
            action: place
            action_index: 3
            frames: [372, 459]
            confidence: 1.0
            constraints: [C1, C3, not C9, C6, C8, C11]
