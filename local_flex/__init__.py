"""local_flex: residential energy flexibility coordinated by multi-agent reinforcement learning.

Data flows scenario -> environment -> (policy | optimiser) -> evaluation:

- :mod:`local_flex.physics`: pure tensor functions, one physical concern each;
- :mod:`local_flex.scenario`: validated parameters, the embedded generator and the data loaders;
- :mod:`local_flex.envs`: the batched TorchRL environment;
- :mod:`local_flex.reference`: the scalar reference implementation (test oracle);
- :mod:`local_flex.evaluation`: rollouts, baselines and the savings metrics.
"""

__version__ = "0.1.0"
