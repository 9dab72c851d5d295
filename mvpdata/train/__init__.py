"""Training: the shared loop (loop.py) and what differs per training (mae.py)."""
