"""The shadowpsr command line and the viser experiment console (the only package that imports viser)."""
