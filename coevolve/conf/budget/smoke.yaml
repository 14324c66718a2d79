# a few generations: for tests and CI
name: smoke
steps: 3000
