"""Built-in pbd-bt skills (grasp, place, pour), installed as the ``pbd_bt_skills`` package."""
