"""Control laws of the seed notes, each with its closed form and its QP."""
