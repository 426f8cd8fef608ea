# The ground-truth pose.
name: gt
