"""cdpr_datasets: synthetic CoGiRo site (rig, targets, renderer) and the dataset reader/writer."""
