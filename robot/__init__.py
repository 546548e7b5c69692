"""The robot: Pinocchio models of the Barrett WAM and other arms, gestures, drivers, shadows."""
