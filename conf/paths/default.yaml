# Relative paths resolve against the directory the command is run from.
data_dir: data
output_dir: outputs
