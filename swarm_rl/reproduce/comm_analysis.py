"""Analysis of the learned communication (paper Fig. com_analysis): for the n = 2 policy of
the sweep (summed inflow: two channels c_1, c_2), the probability of every action over a
grid of inflows, the observation held at two neighbours in opposite bins; and a test of the
"intent vector" reading: is the inflow direction, up to one rotation or reflection of the
plane, the direction of the action whose probability it increases most?"""

from __future__ import annotations

import math
import time
from pathlib import Path

import matplotlib.pyplot as plt
import torch

from swarm_rl.reproduce.comm_sweep import FULL as SWEEP_FULL
from swarm_rl.reproduce.comm_sweep import QUICK as SWEEP_QUICK
from swarm_rl.reproduce.comm_sweep import label, members
from swarm_rl.reproduce.common import Settings, checkpoint_info
from swarm_rl.reproduce.figures import save
from swarm_rl.io.checkpoint import POLICY_FIELDS, build_net, load

NAME = "comm_analysis"
TITLE = "Communication analysis of the n = 2 policy"
LIMIT, POINTS, MIN_RADIUS, PERMUTATIONS = 2.0, 41, 0.5, 2000  # inflow grid [-2, 2]^2: two tanh messages


def opposite_observation(num_bins: int, first: int) -> torch.Tensor:
    """Bin counts of two neighbours in opposite ring sectors ``first`` and ``first + S/2``.

    -> [P]
    """
    sectors = num_bins - 1
    obs = torch.zeros(num_bins, device="cpu")
    obs[first] = obs[1 + (first - 1 + sectors // 2) % sectors] = 1.0
    return obs


@torch.no_grad()
def action_probabilities(net, observation: torch.Tensor, channels: torch.Tensor) -> torch.Tensor:
    """q over a grid of inflows (c_1 along rows, c_2 along columns).

    observation [P], channels [G] -> [G, G, P]
    """
    c1, c2 = torch.meshgrid(channels, channels, indexing="ij")
    inflow = torch.stack([c1, c2], dim=-1)  # [G, G, 2]
    logits, _ = net(observation.expand(*inflow.shape[:2], -1), inflow)
    return logits.softmax(-1)


def intent_alignment(dq: torch.Tensor, channels: torch.Tensor, *, min_radius: float,
                     generator: torch.Generator, permutations: int) -> dict:
    """How well the most-increased sector action follows the inflow direction.

    For each grid inflow c with |c| >= min_radius, a* = argmax over ring actions of
    q(c) - q(0) and theta* its centre angle. With alpha = angle(c), the alignment is
    R = max over s in {+1, -1} of |mean exp(i (theta* - s alpha))|: 1 when a fixed rotation
    (s = +1) or reflection (s = -1) maps inflow directions onto the chosen actions, about 0
    without relation. The null distribution shuffles which angle belongs to which action.

    dq [G, G, P], channels [G] -> dict
    """
    sectors = dq.shape[-1] - 1
    c1, c2 = torch.meshgrid(channels, channels, indexing="ij")
    keep = (c1 ** 2 + c2 ** 2).sqrt() >= min_radius
    alpha = torch.atan2(c2, c1)[keep].double()  # [N]
    best = dq[..., 1:].argmax(-1)[keep]  # [N] sector index 0..S-1
    angles = torch.arange(sectors, dtype=torch.float64, device=alpha.device) * (2 * math.pi / sectors)

    def score(table: torch.Tensor) -> tuple[float, int, float]:
        theta = table[best]
        values = [(torch.polar(torch.ones_like(theta), theta - s * alpha).mean(), s) for s in (1, -1)]
        mean, s = max(values, key=lambda v: v[0].abs().item())
        return mean.abs().item(), s, math.degrees(torch.angle(mean).item())

    r, sign, offset = score(angles)
    null = torch.tensor([score(angles[torch.randperm(sectors, generator=generator, device=generator.device)])[0]
                         for _ in range(permutations)], device="cpu")
    return {"R": r, "sign": sign, "offset_deg": offset, "p_value": (1 + (null >= r).sum().item()) / (1 + permutations),
            "null_95": null.quantile(0.95).item(), "distinct_actions": int(best.unique().numel()), "points": int(keep.sum())}


def run(out_dir: Path, settings: Settings) -> dict:
    t0 = time.perf_counter()
    sweep = SWEEP_QUICK if settings.quick else SWEEP_FULL
    channels = torch.linspace(-LIMIT, LIMIT, 11 if settings.quick else POINTS, device="cpu")
    generator = torch.Generator(device="cpu").manual_seed(settings.seed)
    results, figures, infos = [], [], []
    paths = members(out_dir, settings, sweep, sizes=(2,))
    for seed in sweep["seeds"]:
        path = paths[label(2, seed)]
        payload = load(path, require=POLICY_FIELDS)
        net = build_net(payload)
        infos.append(checkpoint_info(path))
        for first in range(1, 1 + (net.num_bins - 1) // 2):
            obs = opposite_observation(net.num_bins, first)
            q = action_probabilities(net, obs, channels)
            q0 = action_probabilities(net, obs, torch.zeros(1, device="cpu"))[0, 0]
            stats = intent_alignment(q - q0, channels, min_radius=MIN_RADIUS, generator=generator,
                                     permutations=200 if settings.quick else PERMUTATIONS)
            results.append({"training_seed": seed, "bins": [first, int(obs.nonzero()[1])], **stats})
            if seed == sweep["seeds"][0] and first == 1:
                figures.append(_plot_q(q, channels, Path(out_dir) / NAME / "action_probabilities.png"))
                figures.append(_plot_best(q - q0, channels, Path(out_dir) / NAME / "intent.png", stats))
    return {"title": TITLE, "grid": [-LIMIT, LIMIT, len(channels)], "min_radius": MIN_RADIUS,
            "results": results, "figures": [str(f.relative_to(out_dir)) for f in figures],
            "checkpoints": infos, "wall_s": time.perf_counter() - t0}


def _panel(sectors: int, action: int) -> tuple[int, int]:
    """Where action ``a`` sits in a 3 x 3 layout: hold in the middle, sectors by angle."""
    if action == 0:
        return 1, 1
    angle = (action - 1) * 2 * math.pi / sectors
    return 1 - round(math.sin(angle)), 1 + round(math.cos(angle))


def _plot_q(q: torch.Tensor, channels: torch.Tensor, path: Path) -> Path:
    fig, axes = plt.subplots(3, 3, figsize=(9, 8.4), constrained_layout=True)
    extent = [channels[0].item(), channels[-1].item(), channels[0].item(), channels[-1].item()]
    for a in range(q.shape[-1]):
        ax = axes[_panel(q.shape[-1] - 1, a)]
        image = ax.imshow(q[..., a].T.numpy(), origin="lower", extent=extent, vmin=0, vmax=q.max().item())
        ax.set_title(f"q_{a + 1} ({'hold' if a == 0 else f'{(a - 1) * 360 // (q.shape[-1] - 1)} deg'})", fontsize=9)
        ax.set_xlabel("channel 1 (c_1)", fontsize=8)
        ax.set_ylabel("channel 2 (c_2)", fontsize=8)
    fig.colorbar(image, ax=axes, shrink=0.6, label="action probability")
    fig.suptitle("n = 2 policy, two neighbours in opposite bins (0 and 180 deg): q over the inflow")
    return save(fig, path)


def _plot_best(dq: torch.Tensor, channels: torch.Tensor, path: Path, stats: dict) -> Path:
    fig, ax = plt.subplots(figsize=(5.4, 4.6), constrained_layout=True)
    extent = [channels[0].item(), channels[-1].item(), channels[0].item(), channels[-1].item()]
    best = dq[..., 1:].argmax(-1)
    image = ax.imshow(best.T.numpy() * (360 / (dq.shape[-1] - 1)), origin="lower", extent=extent, cmap="hsv", vmin=0, vmax=360)
    fig.colorbar(image, ax=ax, label="direction of the most-increased action [deg]")
    ax.set(xlabel="channel 1 (c_1)", ylabel="channel 2 (c_2)",
           title=f"R = {stats['R']:.2f} (null 95%: {stats['null_95']:.2f}), {stats['distinct_actions']} actions")
    return save(fig, path)


def markdown(data: dict) -> str:
    lines = ["| training seed | bins | R | s | offset [deg] | p (permutation) | null 95% | distinct actions |",
             "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in data["results"]:
        lines.append(f"| {r['training_seed']} | {r['bins']} | {r['R']:.2f} | {r['sign']:+d} | {r['offset_deg']:.0f} | "
                     f"{r['p_value']:.4f} | {r['null_95']:.2f} | {r['distinct_actions']} |")
    return (
        f"Inflow grid c_1, c_2 in [{data['grid'][0]}, {data['grid'][1]}] ({data['grid'][2]} points each), "
        f"points with |c| >= {data['min_radius']}. R: alignment between the inflow direction and the centre "
        "direction of the most-increased ring action after the best rotation (s = +1) or reflection "
        "(s = -1); p: permutation test shuffling the action angles.\n\n" + "\n".join(lines)
        + "\n\n" + "\n\n".join(f"![{Path(f).stem}]({f})" for f in data["figures"]) + "\n"
    )


def claims(data: dict) -> list[dict]:
    main = [r for r in data["results"] if r["bins"][0] == 1]
    rs = sorted(r["R"] for r in main)
    median = rs[len(rs) // 2]
    distinct = sorted(r["distinct_actions"] for r in main)[len(main) // 2]
    significant = all(r["p_value"] < 0.01 for r in main)
    verdict = ("holds" if median >= 0.7 and distinct >= 6 and significant else
               "partly" if median >= 0.4 or significant else "does not hold")
    opposite = [r for r in main if r["sign"] == 1 and abs(abs(r["offset_deg"]) - 180) <= 22.5]
    return [{
        "claim": "The two inflow channels act as a 2-D \"intent vector\": they raise the probability of the "
                 "action closest to the vector's direction.",
        "verdict": verdict,
        "evidence": "alignment R per training seed (bins 0/180 deg): " + ", ".join(f"{r['R']:.2f}" for r in main)
                    + f" (median {median:.2f}; permutation p < 0.01 for all: {significant}; median distinct "
                    f"most-increased actions {distinct} of 8); holds: median R >= 0.7, >= 6 actions, all p < 0.01",
        "figure": data["figures"][1],
    }, {
        "claim": "(Fig. com_analysis caption) With c_1 as x and c_2 as y, the inflow that raises an action points "
                 "opposite to that action's direction.",
        "verdict": "holds" if len(opposite) == len(main) else "partly" if opposite else "does not hold",
        "evidence": "fitted map per training seed (s, offset): " + ", ".join(
            f"{r['sign']:+d}, {r['offset_deg']:.0f} deg" for r in main)
                    + "; holds: s = +1 and offset within 22.5 deg of 180 for every seed (any rotation of the "
                    "message space is an equally good solution, so the offset need not be 180)",
        "figure": data["figures"][1],
    }]
