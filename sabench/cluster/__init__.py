"""Cluster helpers: a real one-node Slurm on this machine (:mod:`sabench.cluster.local_slurm`)."""
