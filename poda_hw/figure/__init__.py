"""The figure the animator describes: sections, chains (legs, neck, spine), locomotion settings, and
loading it from a figure file."""
