"""Synthetic off-road worlds and a LiDAR simulator that writes the RELLIS-3D layout.

Entry point: :func:`terracld.sim.simulate.simulate_dataset`; configuration in
:mod:`terracld.sim.config`.
"""
