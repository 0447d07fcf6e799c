"""`vineyard-nav replay BAG`: a recorded camera stream played live into the node graph, or run
offline through the row fitter and the NMPC in this process, frame by frame, with a summary,
per-frame records and plots."""
