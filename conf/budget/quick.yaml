# A few minutes: small but meaningful.
num_cycles: 10
episodes_per_cycle: 64
train_steps_per_cycle: 100
eval_episodes: 20
