"""`vineyard-nav replay BAG`: a recorded camera stream played live into the node graph, or run
offline through the row fitter and the NMPC in this process, frame by frame, with a summary,
per-frame records and plots. command.py picks the job from the command line; the parameters
(settings), the camera mount (extrinsics), the per-frame fit and NMPC step (frame_processor),
the offline run (offline, summary, outputs, plots), the bag listing (bag_info) and live
playback (publish) each have a module of its own."""

PROGRAM = "vineyard-nav replay"
