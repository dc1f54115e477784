"""Streaming prediction at LiDAR rate (``terracld stream``) and the map export it writes."""
