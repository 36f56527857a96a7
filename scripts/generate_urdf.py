"""Regenerate assets/sprayer.urdf from rollover_gym/params.py (run after changing a parameter)."""

from rollover_gym.sim.urdf import main

if __name__ == "__main__":
    raise SystemExit(main())
