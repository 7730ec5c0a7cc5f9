"""The model: robots, workspaces, Euler conventions, devices (links, joints, shapes) and their
sweeps."""
