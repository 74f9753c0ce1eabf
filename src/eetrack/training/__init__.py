"""Training the models from data: the motion prior and the eigen-templates."""
