"""The bottom layer: pure batched maths (geometry and bins, neighbour lists, dynamics, the
smallest enclosing circle, bottleneck assignment). It imports nothing else of swarm-rl;
every other layer builds on it."""
