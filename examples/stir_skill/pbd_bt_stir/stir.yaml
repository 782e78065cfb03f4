# Stir: while a hand holds a tool that affords stirring, the tool is over (in) a container that
# accepts stirring and keeps moving. Recognised as an action of its own, compiled to the `stir`
# skill this package registers.
format: pbd_bt.action_defs/1
actions:
  stir:
    phase: during_hold
    object: {affordances: [stir]}
    target: {affordances: [accept_stirring]}
    frame_constraints: [C12]
    coverage: {moving: 0.5}
    min_duration_s: 1.0
