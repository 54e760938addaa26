"""Snapshots, units, selections, halos, profiles, power spectra and the command line."""
