# bnash evaluate: one agent with one partner, episodes_per_seed episodes per seed (half in each
# player position). Agent and partner take any policy spec, kind=bayes_nash, or a user's
# class: partner._target_=my_pkg.MyPartner.
defaults:
  - evaluate_schema
  - env: cramped_room
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

agent:
  kind: bayes_nash
  types: [ppo_sp, ppo_noop0.75]
partner:
  policy: h_proxy
# Episode seed s plays the models of training seed s; where those are not shipped, the run refuses,
# naming the missing files. fallback_model_seed=0 plays seed 0's instead (and the run's params say so).
fallback_model_seed: null

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}
