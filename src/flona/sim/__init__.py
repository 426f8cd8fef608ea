"""pybullet simulation of generated scenes: loading, camera, rendering."""
