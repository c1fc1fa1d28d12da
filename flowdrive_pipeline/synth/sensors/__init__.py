"""The sensors: camera and LiDAR rigs (nuPlan's extrinsics and intrinsics), the rasterised render
map they share, the camera renderer and the LiDAR ray caster."""
