# Robot model library (WidowX 250S description, FK/IK). Filled in by the simulator issue.
