"""Files swarm-rl reads and writes: the checkpoint format (``checkpoint``), below the
evaluation, the trainers, export, interop and reproduce, which all read it."""
