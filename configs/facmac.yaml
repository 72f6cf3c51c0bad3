# python -m trainers.facmac : FACMAC (and the MADDPG / IDDPG comparators) on the residential energy system.
# Every value below is a hyperparameter; override any of them on the command line, e.g.
#   python -m trainers.facmac n_homes=30 seed=3 algo.hysteresis_beta=null model.actor=linear device=cuda
defaults:
  - system: default
  - data: generator
  - _self_
  - ablation: none            # a named preset of the ablation (configs/ablation/); applied over the values below

n_homes: null                 # fleet size; null: the data's (CSV homes), or 10 for generated homes
seed: 0
forecast:                     # what homes are told before the day (docs/scenarios.md, "Forecasts")
  kind: realistic             # perfect (foresight: an upper bound) | persistence | noisy | realistic
  lag_days: 1                 # persistence: 1 = the previous day, 7 = the same weekday last week
  carbon_mape: 0.10           # noisy: carbon intensity error (mean absolute percentage)
  t_out_sigma_k: 1.5          # noisy: outdoor temperature error (std, K)
  home_mape: 0.25             # noisy: own demand, PV and trip energy error
  ev_plan: times_known        # known | times_known (plug-in times known, trip energy forecast)
device: cpu
mode: day_ahead               # day_ahead (one [T, 3] plan per home and day) | hourly (one action per step)

observation:                  # what each home sees (docs/environment.md); public grid cost + its own series
  forecast: [grid_cost, t_out, ev_plugged, ev_driving, demand, pv]
  local: null                 # null = the mode's default local scalars
  horizon_steps: null

model:
  actor: conv                 # conv (Conv1d k=3 over the forecast, then dense) | linear (dense only)
  conv_channels: 5
  actor_hidden: [500, 500]
  critic_hidden: [500]
  critic: mlp                 # per-agent critic: mlp (dense) | conv (day-ahead: Conv1d over the plan's hours)
  critic_channels: 16         # width of the conv critic's convolutions
  n_critics: 1                # independent critics (each with its mixer); 2 = TD3's twin critics
  mixer: qmix                 # qmix | qmix_hyper2 | vdn (sum) | vdn_mean (mean over homes)
  mixer_embed_dim: 64
  hyper_hidden: 64

algo:
  loss: facmac                # facmac | maddpg (one centralised critic) | iddpg (independent critics)
  hysteresis_beta: 0.1        # weight of negative TD errors; null = plain TD
  action_l2: 1.0e-3           # actor regulariser on the pre-tanh output
  supervised_coef: 1.0        # C of the supervised demonstration loss; 0 = off
  q_filter: false
  gamma: 0.85                 # irrelevant in day-ahead mode (one-step episodes)
  tau: 0.001                  # soft target update
  loss_function: l2
  reward: savings             # savings (per-home savings vs the comfort-matched baseline of that day) | cost
  policy_delay: 1             # actor and target updates every k-th critic update (TD3: 2)
  target_policy_noise: 0.0    # TD3 target smoothing on bootstrapped targets (hourly): noise std on the target action
  target_noise_clip: 0.5
  ensemble_actor: first       # with n_critics > 1 the actor ascends: first (TD3) | mean | min of the critics
  n_steps: 1                  # multi-step returns (hourly): n rewards summed, bootstrap gamma^n (none past the day)

optim:
  actor_lr: 1.0e-3
  critic_lr: 5.0e-4
  adam_eps: 0.01
  grad_clip_norm: 10.0

collect:
  days_per_iteration: 16      # days simulated per collection (env batch)
  exploration_sigma: 0.1      # Gaussian exploration scale (action units) ...
  sigma_final: null           # ... decaying linearly to this value (null = constant) ...
  sigma_decay_iterations: null  # ... over this many iterations

data:
  val_days: 16                # validation days (learning curves, hyperparameters, the kept actor): never trained on

validation:
  keep_best: false            # keep the actor of the best validation savings (checked every train.eval_every)

replay:
  capacity: 4096              # exploration transitions (days) kept, at most ...
  capacity_home_days: 200000  # ... this many home-days (memory is allocated up front)
  batch_days: 64              # days per batch (at most) ...
  batch_home_days: 2048       # ... and at most this many home-days: large fleets sample fewer days (>= min_days)
  demo_days: 64               # training days solved by the optimiser for demonstrations (0 = none), at most ...
  demo_home_days: 6400        # ... this many home-days (>= min_days)
  min_days: 8
  demo_fraction: 0.25         # exact share of demonstrations in every batch
  demo_anneal_updates: null   # decay the share linearly to 0 over this many updates (null = constant)

train:
  iterations: 60
  updates_per_iteration: 16
  warmup_iterations: 2        # collect before the first update
  eval_every: 20
  checkpoint_every: 20
  stop_after_iterations: null # stop early (as if killed) after this many iterations; for tests of resume

resume: null                  # a run folder (or checkpoint file) to continue
cache_dir: .cache/local_flex  # demonstration store
results_file: results.json

hydra:
  run:
    dir: outputs/facmac/${now:%Y-%m-%d_%H-%M-%S}_${algo.loss}_seed${seed}
  sweep:
    dir: multirun/facmac/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${algo.loss}_seed${seed}
  job:
    chdir: false
