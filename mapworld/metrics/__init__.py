"""Metric suite: comfort bounds now; PDMS/EPDMS simulation, open-loop and multi-modal metrics later."""
