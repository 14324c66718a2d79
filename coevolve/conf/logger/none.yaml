# no experiment tracker: the run directory is the whole record (the default; costs nothing)
name: none
