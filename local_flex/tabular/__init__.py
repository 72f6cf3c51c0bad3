"""The tabular Q-learning family of the paper's comparison (model.md §10, §13): IQL, OIQ and OMQ.

Each home keeps a Q-table over a small local state (the grid cost level, 3 bins) and 10 levels of the aggregated
action mu (:mod:`local_flex.tabular.aggregate`). IQL learns from its own epsilon-greedy exploration on the global
reward; OIQ learns from the optimum's actions (projected onto the mu levels); OMQ learns from the optimum's actions
with marginal rewards (each home's reward minus the reward had it taken the default action, all homes' counterfactuals
from one batched environment step).
"""

from local_flex.tabular.marginal import marginal_rewards
from local_flex.tabular.policy import TabularPolicy, state_index
from local_flex.tabular.qtable import QTables

__all__ = ["QTables", "TabularPolicy", "marginal_rewards", "state_index"]
