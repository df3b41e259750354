# Node parameters of the `default` graph (ROS 2 params-file format). The values mirror
# `teleop experiment thesis-6.2.5-2 --set control_rate_hz=1000`; every parameter is listed in
# docs/nodes.md. Floats need a decimal point (ROS types parameters strictly).
/**:
  ros__parameters:
    rate_hz: 1000.0
    stale_timeout: 0.035
    seed: 1
/master/sim:
  ros__parameters:
    role: master
    reference: cosine
    amplitude: 0.01
    frequency: 0.5
    motion_start: 1.0
    reference_duration: 12.0
    command_timeout: 0.035
/slave/sim:
  ros__parameters:
    role: slave
    material: medium_sponge
    contact_position: 0.01
    contact_start: 0.0
    command_timeout: 0.035
/master/controller:
  ros__parameters:
    mode: bilateral
    predictor: true
    force_feedback: local
    render_point: predicted
    rendering.model: spring_damper_affine
    bilateral.force_damping: 10.0
    bilateral.force_gain: 8.0
    rendering.smoothing: 0.05
/slave/controller:
  ros__parameters:
    hold_stiffness: 400.0
/slave/estimator:
  ros__parameters:
    model: spring_damper_affine
    estimator: rls
    forgetting: 0.999
    standstill_speed: 0.003
    contact_threshold: 0.5
    force_lag: 500.0
    publish_period: 0.01
/channel:
  ros__parameters:
    forward.delay: 0.3
    backward.delay: 0.3
