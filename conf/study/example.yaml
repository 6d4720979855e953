# An example study: the Bayes-Nash agent against PPO_SP on cramped_room, two rounds each, the order
# counterbalanced; a practice game with the greedy cook first; three Likert items and a comment
# after every round.
name: example
conditions:                  # any agent bnash play takes; name: is the condition's label in the data
  - name: bayes_nash
    kind: bayes_nash
    types: [ppo_sp, ppo_noop0.75]
  - name: ppo_sp
    kind: policy
    policy: ppo_sp
rounds_per_condition: 2
layouts: [cramped_room]      # round r of a condition plays layouts[r % len(layouts)]
horizon_steps: 400           # steps per game, as in the 2019 study
tick_ms: 150                 # the 2019 web game's rate
human_seat: 0                # the participant is blue (player 0)
practice:
  rounds: 1
  partner:                   # a fixed partner, not a condition: the greedy cook, no pauses, no noise
    name: greedy_cook
    _target_: bnash.play.quirky_cook.QuirkyCook
    params: {pause_steps: 0, noise: 0.0}
texts:                       # Markdown files, relative to conf/study/
  consent: texts/consent.md
  instructions: texts/instructions.md
questions:                   # asked after every round of a condition
  - id: fluency
    kind: likert
    text: "The team worked fluently together."
    scale: {min: 1, max: 7, labels: [Strongly disagree, Strongly agree]}
  - id: contribution
    kind: likert
    text: "My partner contributed to the team's success."
    scale: {min: 1, max: 7, labels: [Strongly disagree, Strongly agree]}
  - id: trust
    kind: likert
    text: "I trusted my partner to do its part."
    scale: {min: 1, max: 7, labels: [Strongly disagree, Strongly agree]}
  - id: comments
    kind: text
    text: "Anything you noticed about your partner in this round?"
    required: false
    max_chars: 1000
end:
  text: texts/end.md
  completion_code: BNASH-EXAMPLE
open_enrolment: false        # only the links of `bnash study tokens` start a session
limits:
  games_per_token: null      # null: the schedule's 5 games plus 2 for reloads
  message_bytes: 8192
  messages_per_second: 40
