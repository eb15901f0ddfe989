"""Virtual sensors: sliding-mode observer, TDNN, LOLIMOT, synthetic torque."""
