"""Inverse-kinematics control laws of section 3 (eqs. 78–94), each as a closed form and a QP."""
