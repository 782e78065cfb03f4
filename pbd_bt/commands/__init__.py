"""CLI sub-commands. Each module here defines ``register(subparsers)`` and keeps heavy imports
inside its handlers, so ``pbd-bt --help`` and ``pbd-bt validate`` never import the simulator."""
