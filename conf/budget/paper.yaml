name: paper   # the budget's name, tagged on every MLflow run (budget=...)
# The paper's counts: 50 evaluation episodes per scenario and seed; the full training length.
num_cycles: 40
episodes_per_cycle: 256
train_steps_per_cycle: 300
eval_episodes: 50
