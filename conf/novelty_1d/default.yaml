# The 1-D regional-novelty study (task=novelty_1d): a bootstrapped MC-dropout MLP
# ensemble trained on obstacles on the agent's right only (safenav.regional_1d).
samples: 4000          # training pairs (agent heading, obstacle bearing)
steps: 1500            # Adam steps per member
dropout_samples: 20    # MC-dropout masks per member at prediction
