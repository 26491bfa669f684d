"""A limb: a chain of Denavit–Hartenberg joints — forward kinematics and the Jacobian (eq. 1–3), the
pseudoinverse (eq. 4–5) and resolved-rate inverse kinematics with centre angles (eq. 6)."""
