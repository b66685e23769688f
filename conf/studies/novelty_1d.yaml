# Regional novelty in 1-D (Fig. 2): an MLP ensemble with MC-dropout and bootstrapping
# trained only on obstacles on the agent's right, scored on both sides.
experiment: paper_novelty_1d
role: paper
sweep: [task=novelty_1d]
seeds: {smoke: 2, quick: 3, paper: 5}
# (budget= changes no 1-D job; it names the budget on the study's MLflow runs)
budget:
  smoke: [budget=smoke, novelty_1d.steps=100]
  quick: [budget=quick, novelty_1d.steps=800]
  paper: [budget=paper]
folder: .
provides: [novelty_1d]   # written with table1's claims (claims_with)
