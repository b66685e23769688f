name: diag_640k   # the budget's name, tagged on every MLflow run (budget=...)
# Experience budget (H4): 40 cycles x 256 episodes (the cycles and episodes of budget=paper),
# about 640k steps of experience, with the diagnosis's 100 training steps per cycle.
num_cycles: 40
episodes_per_cycle: 256
train_steps_per_cycle: 100
eval_episodes: 50
