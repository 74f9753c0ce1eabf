"""Motion models: the random walk, the PCA motion prior (eqs. 6-8) and the limb dynamics (eq. 9)."""
