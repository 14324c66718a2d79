# a few minutes per run on a laptop core
name: demo
steps: 200000
