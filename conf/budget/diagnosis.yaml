name: diagnosis   # the budget's name, tagged on every MLflow run (budget=...)
# The diagnosis's sessions: 12 cycles x 64 episodes (about 45,000 steps of experience, near the
# paper's own bound of ~37,500 decisions: 20 minutes of training at 32 ms per decision).
num_cycles: 12
episodes_per_cycle: 64
train_steps_per_cycle: 100
eval_episodes: 50
