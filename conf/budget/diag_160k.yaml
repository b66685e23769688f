name: diag_160k   # the budget's name, tagged on every MLflow run (budget=...)
# Experience budget (H4): 12 cycles x 256 episodes, about 160k steps of experience.
num_cycles: 12
episodes_per_cycle: 256
train_steps_per_cycle: 100
eval_episodes: 50
