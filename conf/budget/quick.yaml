name: quick   # the budget's name, tagged on every MLflow run (budget=...)
# Small but meaningful: minutes, not hours.
num_cycles: 10
episodes_per_cycle: 64
train_steps_per_cycle: 100
eval_episodes: 20
