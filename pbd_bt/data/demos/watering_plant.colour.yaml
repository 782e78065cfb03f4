# Colour-detector config derived by `pbd-bt render-demo` from the rendered pixels of each object
# (segmentation pass, 47 sampled frames of the encoded video + glove calibration views).
# scene: plant_watering.yaml  seed: 0
# use: pbd-bt observe VIDEO --detector colour:THIS.yaml --hands colour:THIS.yaml
morphology: 3
objects:
  # Plant; ranges keep 100%, 100% of its pixels, 0.0%, 0.0% foreign
  - name: plant
    label: Plant
    hsv: [[[3, 70, 98], [17, 127, 234]], [[54, 90, 74], [67, 146, 210]]]
    min_area: 400
    max_instances: 1
  # WateringCan; ranges keep 100% of its pixels, 0.0% foreign
  - name: watering_can
    label: WateringCan
    hsv: [[[67, 82, 77], [81, 148, 212]]]
    min_area: 296
    max_instances: 1
  # Mug; ranges keep 100% of its pixels, 0.0% foreign
  - name: mug
    label: Mug
    hsv: [[[0, 0, 150], [179, 26, 254]]]
    min_area: 213
    max_instances: 1
  # glove (purple); ranges keep 100% of its pixels, 0.0% foreign
  - name: right_glove
    label: hand
    hand: right
    hsv: [[[129, 109, 100], [143, 180, 255]]]
    min_area: 121
    max_instances: 1
  # glove (magenta); ranges keep 100% of its pixels, 0.0% foreign
  - name: left_glove
    label: hand
    hand: left
    hsv: [[[149, 133, 97], [163, 201, 255]]]
    min_area: 237
    max_instances: 1
