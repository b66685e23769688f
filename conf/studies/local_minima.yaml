# Escaping local minima (Fig. 6): a static obstacle on the line from the start to the
# goal, far (easy) or close to the start (challenging), the same in every episode;
# lambda_v held constant at 200 against the paper's increasing schedule. The figure is
# the collision rate of the training episodes per cycle, from the runs' metric history.
# The paper gives no budget for this study; ours is a 12-cycle session.
experiment: paper_local_minima
role: paper
sweep: [model=aware, pedestrian=static, "layout=easy,challenging", "mpc=constant,paper"]
seeds: {smoke: 2, quick: 3, paper: 5}
budget:
  smoke: [budget=smoke, budget.num_cycles=2, budget.episodes_per_cycle=4, budget.train_steps_per_cycle=3, budget.eval_episodes=4]
  quick: [budget=quick, budget.num_cycles=6, budget.episodes_per_cycle=16, budget.train_steps_per_cycle=50, budget.eval_episodes=20]
  paper: [budget=paper, budget.num_cycles=12, budget.episodes_per_cycle=32, budget.train_steps_per_cycle=100, budget.eval_episodes=50]
folder: .
provides: [local_minima]   # written with table1's claims (claims_with)
