# the hand-designed body, brain evolved
name: fixed
