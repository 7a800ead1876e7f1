# rl_zoo3 hyperparameters for the residual walking envs; the same values as train/ppo.py's defaults
# (tests/test_train.py checks that they agree). Run from the repository root:
#   python -m rl_zoo3.train --algo ppo --env toro_gym/WalkMixed-v0 --gym-packages toro_gym \
#       -conf train/hyperparams/ppo.yml --vec-env subproc -tb runs/zoo/tb -f runs/zoo
# The callbacks come from train/ppo.py: ResidualInitCallback zeroes the policy's last layer at the start
# (the initial mean action is 0: the model-based baseline), WalkMetricsCallback logs the walk/* scalars.
toro_gym/WalkMixed-v0: &walk
  policy: 'MlpPolicy'
  n_timesteps: !!float 1e6
  n_envs: 2
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  learning_rate: !!float 3e-4
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.03
  use_sde: false
  sde_sample_freq: -1
  policy_kwargs: "dict(
                    net_arch=dict(pi=[64, 64], vf=[64, 64]),
                    activation_fn=nn.Tanh,
                    log_std_init=-1.75,
                    ortho_init=True
                  )"
  callback:
    - train.ppo.ResidualInitCallback
    - train.ppo.WalkMetricsCallback

toro_gym/Walk-v0:
  <<: *walk
toro_gym/WalkFlat-v0:
  <<: *walk
toro_gym/WalkRough-v0:
  <<: *walk
toro_gym/WalkGravel-v0:
  <<: *walk
toro_gym/WalkGrass-v0:
  <<: *walk
toro_gym/WalkMattress-v0:
  <<: *walk
toro_gym/WalkPush-v0:
  <<: *walk
