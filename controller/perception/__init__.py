"""Perception of the dual-arm controller: what shares the arms' workspace (issue #7).

geometry.py   the arms' collision capsules (the physics' figures) placed by Pinocchio
occupancy.py  the occupancy map (coal OcTree) from point clouds: crop, self-filter, rebuild
distance.py   distance / margin queries between the capsules and the map (coal)
replan.py     local (and fallback global) replanning of a carry's tail around the map
monitor.py    the obstacle monitor: a worker thread the control loop hands snapshots to
synthetic.py  ray-cast depth clouds of boxes for the tests and the bench
cloud_codec.py, cloud_client.py  clouds from the (emulated) depth sensor over TCP

Pure computation except monitor.py's worker thread; no sockets here but the cloud client's.
"""
