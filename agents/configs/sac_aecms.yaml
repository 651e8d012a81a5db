# SAC warm-started by imitating adaptive ECMS (agents.warmstart), then trained by SAC on the
# env's reward. Loaded strictly: unknown keys raise.
#
# What keeps SAC's own updates from undoing the imitation (docs/RESULTS.md, "SAC"):
# * gamma 0.9: the reward already prices the battery charge at its fuel value (Eq. 3.30),
#   so the action matters mostly through this step's reward and the next few seconds
#   (engine state, SOC window); a 10-s horizon (the preview's) makes the critic's target
#   dominated by what the action changes instead of by the cycle ahead's demand;
# * the clone's exploration is set (log_std -2: pre-squash std 0.14) instead of SB3's
#   untrained head (std ~1, which spans most of [-1, 1] after tanh);
# * the critics learn first (critic pre-training on the teacher's transitions, then the
#   actor held for actor_hold_steps while the critics learn from the clone's own rollouts),
#   and faster than the actor afterwards (actor_lr_scale 0.05: the actor's rate is 1/20 of
#   the critics'), with wider critics (128x128) for the jump in cost at the engine-off
#   threshold (u = -0.77);
# * a fixed, small entropy coefficient (1e-4): "engine off" is the action bound (u = -1,
#   tanh saturated), where the squashed policy's log-density gradient pushes the mean
#   towards the interior; with SB3's auto coefficient (~0.01) that push outweighs the
#   critic's gradient (scaled there by tanh' ~ 0.04) and moves engine-off states across
#   the threshold (u = -0.77) into low-power engine operation;
# * the reward prices a charge above the initial SOC as the harness's Eq. 3.31 does, not
#   at the parked-charging price of the env's reward (surplus_credit 0.7; Eq. 3.31 credits
#   0.73 eta_d on UDDS with DP's fuel per metre):
#   on the env's reward SAC learns to charge to the SOC ceiling, which pays there.
algo: sac
policy: MlpPolicy
n_envs: 4
hyperparams:
  learning_rate: 5.0e-5
  buffer_size: 200000
  learning_starts: 0
  batch_size: 256
  tau: 0.005
  gamma: 0.9
  train_freq: 1
  gradient_steps: 1
  ent_coef: 1.0e-4
policy_kwargs:
  net_arch: {pi: [64, 64], qf: [128, 128]}
  activation_fn: ReLU
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
  clip_reward: 10.0
init_action: null
eval:
  freq: 2500
  cycles: [udds]
  patience: 0
  min_delta_mpg: 0.01
checkpoint_freq: 2500
env_kwargs: {}
surplus_credit: 0.7
warm_start:
  teacher: aecms
  episodes: 4
  noise: 0.3
  epochs: 60
  learning_rate: 1.0e-3
  batch_size: 256
  critic_steps: 5000
  log_std: -2.0
  actor_hold_steps: 10000
  actor_lr_scale: 0.05
