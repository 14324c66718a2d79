# the reproduction study on 2 cores (docs/results.md): 5e6 steps per run, reached through
# milestones (budget.steps=2000000 first; the same command with a larger budget extends)
name: study
steps: 5000000
