name: chosen   # the budget's name, tagged on every MLflow run (budget=...)
# The chosen settings' sessions (study table1_chosen): 40 cycles x 256 episodes with 100 training
# steps per cycle, the largest size of the diagnosis's experience-budget hypothesis (H4, about
# 410k steps of experience), where every fixed-state AUROC and on-policy ratio was highest.
num_cycles: 40
episodes_per_cycle: 256
train_steps_per_cycle: 100
eval_episodes: 50
