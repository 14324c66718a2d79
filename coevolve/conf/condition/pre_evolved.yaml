# the body frozen to the best individual of a finished co-evolving run of the same robot; a fresh
# brain evolves. Give one of:
#   condition.source=<co-evolving run dir>
#   condition.source_sweep=<co-evolving sweep dir>   (takes <sweep>/<robot>/coevolving/seed_<seed>)
name: pre_evolved
source: null
source_sweep: null
