"""Relative-attribute models trained on OSR: dataset reader, rankers, model files, training."""
