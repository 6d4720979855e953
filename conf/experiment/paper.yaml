# @package _global_
# The paper's two experiments on the shipped cramped_room models.
# Experiment 1: every agent is paired with PPO_SP. Experiment 2: with H_proxy (held-out human proxy).
name: paper
# Episode seed s plays training seed s's models (cramped_room ships seeds 0-4). On a layout with
# fewer seeds, fallback_model_seed=0 plays seed 0's instead, and the results say so.
fallback_model_seed: null
partners:
  exp1_ppo_sp: {name: PPO_SP, policy: ppo_sp}
  exp2_h_proxy: {name: H_proxy, policy: h_proxy}
conditions:
  without_human_data:
    agents:
      - {name: PPO_SP, policy: ppo_sp}
      - {name: PPO_noop0.75, policy: ppo_noop0.75}
      - {name: Bayes-Nash, kind: bayes_nash, types: [ppo_sp, ppo_noop0.75]}
  with_human_data:
    agents:
      - {name: PPO_BC, policy: ppo_bc}
      - {name: PPO_noop0.75, policy: ppo_noop0.75}
      - {name: Bayes-Nash, kind: bayes_nash, types: [ppo_bc, ppo_noop0.75]}
