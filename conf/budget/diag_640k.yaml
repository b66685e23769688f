name: diag_640k   # the budget's name, tagged on every MLflow run (budget=...)
# Experience budget (H4): 40 cycles x 256 episodes (the cycles and episodes of budget=paper),
# with the diagnosis's 100 training steps per cycle: 411,683 steps of experience on average in the
# base cell (results/diagnosis/budget.md; the name is the estimate at the paper's dt of 0.1 s).
num_cycles: 40
episodes_per_cycle: 256
train_steps_per_cycle: 100
eval_episodes: 50
