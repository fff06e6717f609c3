"""A robot controller written in Python: a toy go-to-reference-point law.

Each robot steers to its group's reference point (group g: (3 g, 0)) with a PD law, and keeps
away from the robots it hears (every robot broadcasts its position and group on the range
channel). Not one of the thesis's controllers: an example of the Python controller API.

    # in-process (one Python object per robot through a factory):
    import swarmseg
    from goto_robot import GoTo
    sim = swarmseg.Sim(swarmseg.Scenario(), controller=GoTo)
    sim.step(100)

    # as robot processes of a live run:
    swarmseg run --steps 200 --robot-cmd "python examples/python/goto_robot.py"
"""

import math


class GoTo:
    kp = 0.5  # pull to the reference point, 1/s^2
    kd = 1.0  # velocity damping, 1/s
    krep = 0.5  # push from robots heard closer than `near`
    near = 1.0  # m

    def __init__(self, robot: int, group: int):
        self.robot = robot
        self.group = group

    def step(self, obs):
        x, y, _ = obs["position"]
        vx, vy, _ = obs["velocity"]
        rx, ry = 3.0 * obs["group"], 0.0
        ax = self.kp * (rx - x) - self.kd * vx
        ay = self.kp * (ry - y) - self.kd * vy
        for sender, channel, (ox, oy, _g) in obs["inbox"]:
            dx, dy = x - ox, y - oy
            d = math.hypot(dx, dy)
            if 0.0 < d < self.near:
                ax += self.krep * (self.near - d) * dx / d
                ay += self.krep * (self.near - d) * dy / d
        # acceleration, and a message (list of floats) broadcast on the range channel
        return (ax, ay), [x, y, float(obs["group"])]


if __name__ == "__main__":
    import swarmseg.robot

    swarmseg.robot.serve(GoTo)
