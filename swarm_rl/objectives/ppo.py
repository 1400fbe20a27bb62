"""PPO through the unrolled messages, with an optional pull towards the imitation policy.

torchrl's ``ClipPPOLoss`` gets, as its actor, the categorical actor whose logits come from
:class:`~swarm_rl.modules.unroll.UnrollModule`: the log-probabilities of a recorded
``l``-step segment are recomputed through the messages (differentiable, as in imitation),
so the clipped surrogate reaches every earlier step's outflow. The ratio is per agent
(``[N, l, K, 1]``) and the swarm's GAE advantage (``[N, l, 1]``, from the centralized
critic) is broadcast over the agents. ``kl_coef > 0`` adds ``KL(pi_ref || pi)`` towards the
frozen reference (imitation) network, unrolled on the same segment (from the inflow the
acting policy recorded at the segment's start: the reference's own messages before the
segment are not simulated).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import ClipPPOLoss, LossModule, ValueEstimators

from swarm_rl import keys
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor
from swarm_rl.modules.unroll import UnrollModule, unroll


def reference_kl(logits: torch.Tensor, reference_logits: torch.Tensor) -> torch.Tensor:
    """logits, reference_logits [..., P] -> mean over [...] of ``KL(ref || current)``."""
    log_p = torch.log_softmax(logits, dim=-1)
    log_ref = torch.log_softmax(reference_logits, dim=-1)
    return (log_ref.exp() * (log_ref - log_p)).sum(-1).mean()


class FinetuneLoss(LossModule):
    """Clipped PPO (torchrl ``ClipPPOLoss``) on segments, plus ``kl_coef * loss_kl``.

    Returns ``loss`` (the sum to minimise), its terms ``loss_objective``, ``loss_critic``,
    ``loss_kl`` (with gradients), and ``entropy``, ``clip_fraction``, ``kl_approx``.

    Keyword Args:
        net: the distributed policy being trained.
        critic: ``TensorDictModule`` writing ``"state_value"`` from the global state.
        reference: frozen network of ``loss_kl`` (required when ``kl_coef > 0``).
        clip_epsilon, entropy_coef, critic_coef: ClipPPOLoss's.
        kl_coef: weight of ``KL(pi_ref || pi)``.
        gamma, lmbda: GAE's discount and trace parameter.
    """

    def __init__(
        self, *, net: DistributedPolicyNet, critic: TensorDictModule, reference: DistributedPolicyNet | None,
        clip_epsilon: float, entropy_coef: float, critic_coef: float, kl_coef: float, gamma: float, lmbda: float,
    ):
        super().__init__()
        if kl_coef > 0 and reference is None:
            raise ValueError("kl_coef > 0 needs a reference network")
        self.net, self.reference, self.kl_coef = net, reference, kl_coef
        self.ppo = ClipPPOLoss(
            make_actor(net, log_prob=True, module=UnrollModule(net)), critic, clip_epsilon=clip_epsilon,
            entropy_coeff=entropy_coef, critic_coeff=critic_coef, normalize_advantage=True,
            loss_critic_type="smooth_l1", functional=False,
        )
        self.ppo.set_keys(action=keys.ACTION, sample_log_prob=keys.ACTION_LOG_PROB, value=keys.STATE_VALUE,
                          reward=keys.TEAM_REWARD, advantage=keys.ADVANTAGE, value_target=keys.VALUE_TARGET,
                          done=keys.DONE, terminated=keys.TERMINATED)
        self.ppo.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=lmbda)

    @torch.no_grad()
    def advantages(self, batch: TensorDictBase) -> TensorDictBase:
        """Writes ``"advantage"`` and ``"value_target"`` into a ``[E, T]`` collector batch."""
        reward = batch.get(("next", *keys.REWARD))  # [E, T, K, 1], equal for every agent
        batch.set(("next", keys.TEAM_REWARD), reward.mean(-2))
        return self.ppo.value_estimator(batch)

    def forward(self, segment: TensorDictBase) -> TensorDict:
        out = self.ppo(segment)
        loss_kl = torch.zeros((), device=out["loss_objective"].device)
        if self.kl_coef > 0:
            with torch.no_grad():
                reference_logits = unroll(self.reference, segment)
            loss_kl = reference_kl(unroll(self.net, segment), reference_logits)
        total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"] + self.kl_coef * loss_kl
        return TensorDict(
            {"loss": total, "loss_objective": out["loss_objective"], "loss_critic": out["loss_critic"],
             "loss_kl": loss_kl,
             "entropy": out["entropy"], "clip_fraction": out["clip_fraction"], "kl_approx": out["kl_approx"]},
            batch_size=[],
        )
