"""The robot side of a network link: a robot on another computer, served over gRPC and practised from
the supervisor.

    robot.proto       the protocol both sides agree on (package dbap.robot.v1), and its generated stubs
                      robot_pb2.py, robot_pb2_grpc.py (regenerate with the command in its header)
    interface.py      `Robot`: the few methods a lab writes for its arm, and the `RobotSpec` it declares
    server.py         `serve_robot`: the robot's computer's server (token check, faults for tests)
    safety.py         what the robot side enforces whatever the client says: clipping, the lease, the watchdog
    tokens.py         the robot's token (the robot keeps only its hash)
    client.py         `RobotClient`: the supervisor's side, its errors and the link's record
    kitchen_robot.py  the MuJoCo kitchen (sim/) as a served robot
    gym_kitchen.py    the stock gymnasium-robotics FrankaKitchen-v1 as a served robot (the docs' example)
    lerobot_adapter.py  any LeRobot-style robot (connect, get_observation, send_action) as a `Robot`
    remote_env.py     the supervisor's practice env over a `RobotClient`
    target.py         which robot a run practises on, as the server's settings resolve it

It imports nothing of app/ (app.config imports target.py) and of the rest only `sim` and
`core.interfaces`: no torch, core.agents, storage, app.api or app.runs, so the robot's computer needs
neither the learner nor the database.
"""
