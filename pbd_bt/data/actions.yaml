# Built-in action definitions (format pbd_bt.action_defs/1), in the paper's constraint terms.
# Users add actions with a file of the same format: pbd-bt recognise --actions my_actions.yaml
#
# Every action is recognised relative to a *hold episode* of (hand h, object o): a run of C5
# (hand near the object, gaps bridged) lasting at least th_n frames (C7) during which the
# object moves with the hand (C9) and leaves its resting place. The phase says which part:
#   hold_start   the start of an episode: contact until the object has left its rest (pick)
#   hold_end     the end of an episode: from the last carrying motion to release,
#                followed by C6/C8 (hand away), not C9, and C11 (object on the table) (place)
#   during_hold  frames inside the episode where `frame_constraints` hold for a `target`
#                (gaps bridged), at least min_duration_s long, and where each constraint in
#                `coverage` holds on at least that fraction of the segment's frames (pour)
# Roles: `object` is the held (active) object o; `target` the passive object p.
format: pbd_bt.action_defs/1
actions:
  pick:
    phase: hold_start
    object: {active: true, affordances: [pick]}          # C1, C3(pick)
  place:
    phase: hold_end
    object: {active: true, affordances: [place]}         # C1, C3(place)
  pour:
    phase: during_hold
    object: {active: true, affordances: [pour]}          # C1, C3(pour)
    target: {active: false, affordances: [accept_pouring]}  # C2, C4(accept_pouring)
    frame_constraints: [C12]                             # o above p
    coverage: {C10: 0.3}                                 # tilted for a good part of it
    min_duration_s: 0.5
