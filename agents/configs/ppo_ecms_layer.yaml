# PPO acting through adaptive ECMS (agents.ecms_layer): the network's action scales A-ECMS's
# equivalence factor, s = C_v exp(0.25 a), and ECMS picks the power split for the demand and
# SOC in the observation. The untrained policy (a = 0) is adaptive ECMS itself; PPO learns
# where, given the speed preview and the SOC, battery energy should be priced higher or
# lower. Trained on the env's reward with a surplus priced as the harness prices it
# (surplus_credit, see agents.factories.surplus_credit_wrapper). Loaded strictly.
algo: ppo
policy: MlpPolicy
n_envs: 4
hyperparams:
  learning_rate: 3.0e-4
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  gamma: 0.9            # the reward already prices the charge: a short horizon, less variance
  gae_lambda: 0.9
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
policy_kwargs:
  net_arch: [64, 64]
  activation_fn: Tanh
  log_std_init: -1.5    # std 0.22: factor x exp(+-0.06) exploration around A-ECMS
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
  clip_reward: 10.0
init_action: 0.0        # start at adaptive ECMS exactly
eval:
  freq: 16384
  cycles: ["synthetic:101", "synthetic:102"]   # validation: neither training episodes nor held-out cycles
  patience: 0
  min_delta_mpg: 0.01
checkpoint_freq: 16384
env_kwargs: {}
surplus_credit: 0.7
action_layer:
  kind: aecms_equivalence
  log_range: 0.25
warm_start:
  teacher: null
