"""The MuJoCo side: the native Kirchhoff passive-force plugin, simulation, recording, CLI."""
