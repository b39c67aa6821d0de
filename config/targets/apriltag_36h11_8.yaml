# One AprilTag (family tag36h11, id 8) as the target: its black square is 53 mm across. The target
# points are its 4 outer corners in the tag frame (origin at the centre, x right, y up as printed,
# z out of the print): top-left, top-right, bottom-right, bottom-left (vision.fiducial). Print it
# with `socovs-target print config/targets/apriltag_36h11_8.yaml` and keep the white quiet zone.
fiducial: {family: apriltag_36h11, id: 8, size: 0.053}
