"""The deployment layer: the simulated Loihi chip, energy models and NIR export. Each takes a
PopSAN (and arrays), never a run folder; imports the model layer only. Paper Sec. 2.4, Table 2."""
