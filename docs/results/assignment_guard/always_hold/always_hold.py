"""A policy that always holds, behind the particle-assignment guard (docs/results/assignment_guard/README.md).

Run from the checkout root: python docs/results/assignment_guard/always_hold/always_hold.py
"""

import torch
from tensordict.nn import TensorDictModuleBase

from swarm_rl import keys
from swarm_rl.evaluation.episodes import run_episodes
from swarm_rl.deploy.guard import hold_action
from swarm_rl.tasks import make_env, make_guard

torch.set_num_threads(1)


class Hold(TensorDictModuleBase):
    """Every agent holds."""

    def __init__(self, action: int):
        super().__init__()
        self.action = action
        self.in_keys, self.out_keys = [keys.POSITIONS], [keys.ACTION]

    def forward(self, td):
        td.set(keys.ACTION, torch.full(td.get(keys.POSITIONS).shape[:-1], self.action, dtype=torch.int64))
        return td


for k, trials in [(10, 100), (20, 100), (50, 25)]:
    env = make_env("particle_assignment", num_agents=k, batch_size=[trials], seed=1000)
    episodes = run_episodes(env, make_guard(Hold(hold_action(env.action_centres)), env))
    print(f"K = {k}, {trials} trials: CR {100 * episodes.success.float().mean():.0f}%, "
          f"mean t_PA {episodes.times.nanmean():.1f}", flush=True)
