"""The image likelihood: features, distance transforms, the chamfer and silhouette terms."""
