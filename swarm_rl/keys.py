"""Every TensorDict key used by swarm-rl, defined once.

Per-agent data lives under the group ``"agents"`` (TorchRL's multi-agent convention);
global data (the state the centralized expert reads, episode metrics, done flags) lives
at the root.
"""

AGENTS = "agents"

# Per-agent entries, shape [*B, K, ...].
OBSERVATION = (AGENTS, "observation")  # [*B, K, P] bin counts (PA: [*B, K, 3P]; guided navigation: 2P)
ACTION = (AGENTS, "action")  # [*B, K] index of the chosen action centre
SHIELD_CHANGED = (AGENTS, "shield_changed")  # [*B, K] bool: the connectivity shield replaced the action
GUARD_CHANGED = (AGENTS, "guard_changed")  # [*B, K] bool: the guard replaced the action
WRAPPER_CHANGES = {"shield": SHIELD_CHANGED, "guard": GUARD_CHANGED}  # wrapper -> its flag
EXPERT_ACTION = (AGENTS, "expert_action")  # [*B, K] the centralized expert's label
# [*B, K, P] bool: the actions that keep every visibility link (emitted with shield_labels)
ALLOWED_ACTIONS = (AGENTS, "allowed_actions")
EXPERT_TARGET = (AGENTS, "expert_target")  # [*B, K] int64 target of each agent in the expert's assignment
ADJACENCY = (AGENTS, "adjacency")  # [*B, K, K] bool, i sees j
NEIGHBOUR_BINS = (AGENTS, "neighbour_bins")  # [*B, K, K] bin of j in i's view, P = none
# (sparse layout, swarm_rl.core.neighbours: [*B, K, D], the bin of neighbours[..., i, d])
NEIGHBOURS = (AGENTS, "neighbours")  # [*B, K, D] int64 neighbour lists, ascending, K = padding
MESSAGE = (AGENTS, "message")  # recurrent message state (primed by the policy)
REWARD = (AGENTS, "reward")  # [*B, K, 1]
RELATIVE_POSITIONS = (AGENTS, "relative_positions")  # [*B, K, K, 2] j seen from i (noisy views only)

# Faults (swarm_rl.transforms.faults).
FAILURE_STEP = (AGENTS, "failure_step")  # [*B, K] int64 step at which the agent fails (never: max)
FAILED = (AGENTS, "failed")  # [*B, K] bool, the agent has stopped and went silent

# Global state for the expert (and, later, centralized critics).
STATE = "state"
POSITIONS = (STATE, "positions")  # [*B, K, 2]
VELOCITIES = (STATE, "velocities")  # [*B, K, 2]
PREVIOUS_ACTION = (STATE, "previous_action")  # [*B, K] int64, with the previous_action observation block
TARGETS = (STATE, "targets")  # [*B, K, 2] (particle assignment only)
GOAL = (STATE, "goal")  # [*B, 2] the goal point (guided navigation only)
INFORMED = (STATE, "informed")  # [*B, K] bool, the agents that know the goal (guided navigation only)
EXPERT_PRICES = "expert_prices"  # [*B, K] target prices of the expert's assignment (its warm start)

# Episode bookkeeping and metrics.
STEP_COUNT = "step_count"  # [*B, 1] steps taken since the last reset
DIAMETER = "diameter"  # [*B, 1] largest pairwise distance (rendezvous)
NUM_COVERED = "num_covered"  # [*B, 1] targets with an agent within eps (assignment)
NUM_ARRIVED = "num_arrived"  # [*B, 1] agents within eps of the goal (guided navigation)
GOAL_STEPS = "goal_steps"  # [*B, 1] consecutive states in which the goal held (env goal_hold > 0)

DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"
RESET = "_reset"

# Learned policy.
LOGITS = (AGENTS, "logits")  # [*B, K, P] action scores of the distributed policy
IS_INIT = "is_init"  # [*B, 1] set by torchrl's InitTracker on the first step of an episode

# Reward-based fine-tuning (PPO).
ACTION_LOG_PROB = (AGENTS, "action_log_prob")  # [*B, K] log-probability of the sampled action
TEAM_REWARD = "team_reward"  # [*B, 1] the swarm's reward (every agent's, they are equal)
STATE_VALUE = "state_value"  # [*B, 1] the centralized critic's value of the global state
ADVANTAGE = "advantage"  # [*B, 1] GAE advantage
VALUE_TARGET = "value_target"  # [*B, 1] GAE return, the critic's regression target
