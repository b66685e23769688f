name: smoke   # the budget's name, tagged on every MLflow run (budget=...)
# The whole pipeline at a tiny size: for tests, not for numbers.
num_cycles: 2
episodes_per_cycle: 8
train_steps_per_cycle: 3
eval_episodes: 4
