# the paper: 1e8 environment steps per run (hours on 2 cores)
name: paper
steps: 100000000
