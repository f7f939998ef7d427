"""Evaluation metrics: nuScenes open-loop planning (open_loop.py) and NAVSIM PDMS / EPDMS (pdms.py)."""
