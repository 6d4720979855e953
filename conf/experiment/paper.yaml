# @package _global_
# The paper's two experiments on the shipped cramped_room models.
# Experiment 1: every agent is paired with PPO_SP. Experiment 2: with H_proxy (held-out human proxy).
name: paper
# Only training seed 0 is shipped so far for most models: every episode seed plays seed 0's models
# and the results say so. Set null once bnash/models/cramped_room holds seeds 1-4 (bnash pipeline).
fallback_model_seed: 0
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
