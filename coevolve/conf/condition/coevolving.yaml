# body genes and brain evolved together, body genes starting at 0 (hand-designed)
name: coevolving
