name: diag_10k   # the budget's name, tagged on every MLflow run (budget=...)
# Experience budget (H4): 12 cycles x 16 episodes, about 10k steps of experience.
num_cycles: 12
episodes_per_cycle: 16
train_steps_per_cycle: 100
eval_episodes: 50
