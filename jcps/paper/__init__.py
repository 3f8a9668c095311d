"""The paper's reproduction: its figures, the arm's rendering, the illustrations,
``reproduce`` (every experiment and figure of a profile) and the report that tests the
paper's claims on stored results."""
