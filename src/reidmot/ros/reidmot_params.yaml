# Parameters of `reidmot ros2` (node reidmot_tracker), for --ros-args --params-file and reidmot.launch.yaml.
# Every TrackerConfig field is a parameter of the same name; docs/robot.md lists the node's own parameters.
/**:
  ros__parameters:
    preset: default
    classes: Pedestrian
    detections_topic: /reidmot/detections        # precomputed 3D boxes (PointCloud2 table, camera_rect)
    image_topic: /camera/image_raw
    camera_info_topic: /camera/camera_info
    markers_topic: /reidmot/tracks/markers
    tracks_topic: /reidmot/tracks
    status_topic: /reidmot/status                # "ready" once warmed up (transient local), "stopped"
    diagnostics_topic: /diagnostics
    input_reliability: auto                      # reliable where every publisher is reliable, else best effort
    queue_depth: 1                               # frames waiting while one is tracked; older ones are dropped
    sync_slop: 0.05                              # s
    sync_timeout: 0.2                            # s
    frame_rate: 10.0                             # Hz (velocities in m/s)
    frame_period: 0.1                            # s
    reset_on_jump_back: 0.5                      # s
    gap_warn: 1.0                                # s
    marker_lifetime: 0.5                         # s
    output_frame: camera_rect
    ego_motion: false
    max_age: 10
    min_hits: 5
