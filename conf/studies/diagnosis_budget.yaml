# Diagnosis, H4: the experience budget of a session (8k, 32k, 127k and 412k steps of experience
# in the base cell, results/diagnosis/budget.md; conf/budget/diag_*.yaml), in the base cell. Tuning seeds 100-104.
# At the smoke and quick budgets one size runs (enough to test the pipeline).
experiment: diagnosis
role: diagnosis
diagnosis: {title: "H4: the experience budget of a session", by: budget}
seed_start: 100
sweep: ["model=aware,unaware", "+scenario=all", detection=true, +setting=base]
seeds: {smoke: 2, quick: 2, paper: 5}
budget:
  smoke: [budget=smoke]
  quick: [budget=quick]
  paper: ["budget=diag_10k,diagnosis,diag_160k,diag_640k"]
folder: diagnosis
outputs: [diagnosis]
