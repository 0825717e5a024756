"""CNN classifier (PyTorch): model, training, parameter study and a classification service."""
