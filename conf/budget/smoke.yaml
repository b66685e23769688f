# The whole pipeline in well under a minute: for tests, not for numbers.
num_cycles: 2
episodes_per_cycle: 8
train_steps_per_cycle: 3
eval_episodes: 4
