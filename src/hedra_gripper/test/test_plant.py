"""The gripper plant for the mock board: motor, spool, spring, linkage, objects."""

from hedra_gripper.plant import GripperPlant, make_object
import pytest


def run(plant, target_pull, seconds, kp=0.01, dt=0.002):
    """Drive the plant with the board's default P position loop toward a pull."""
    target = target_pull * plant.counts_per_metre
    for _ in range(int(seconds / dt)):
        duty = max(-1.0, min(1.0, kp * (target - plant.position_counts)))
        plant.step(dt, duty)


def test_closes_on_nothing_and_springs_back():
    plant = GripperPlant()
    assert plant.aperture == pytest.approx(0.045, abs=1e-4)
    run(plant, plant.model.max_pull, 2.0)
    assert plant.aperture < 0.002
    assert plant.tension == pytest.approx(plant.model.spring_force(plant.pull), rel=0.05)
    closed = plant.aperture
    plant.step(0.5, 0.0)  # bridge off: the 156:1 gearbox holds against the spring
    assert plant.aperture == pytest.approx(closed, abs=1e-4)
    plant.step(0.1, -0.05)  # a little reverse duty: the spring helps it open
    assert plant.aperture > closed + 0.001
    run(plant, 0.0, 2.0)  # the position loop unwinds the cable; the spring opens the jaws
    assert plant.aperture > 0.044
    assert plant.tension == pytest.approx(0.0, abs=0.1)


@pytest.mark.parametrize('name', ['ball', 'toy'])
def test_stops_on_object_near_its_size(name):
    plant = GripperPlant(obj=make_object(name, offset=(0.004, -0.003)))
    run(plant, plant.model.max_pull, 2.0)  # full duty, no current limit: ~38 N of tension
    radius = plant.obj.radius
    assert radius - 0.013 < plant.aperture < radius
    assert plant.grip_force() > 1.0
    assert plant.can_lift()
    cx, cy = plant.object_centre
    assert abs(cx) < 1e-3 and abs(cy) < 1e-3  # pushed onto the axis


def test_rigid_toy_deforms_less_than_soft_ball():
    ball = GripperPlant(obj='ball')
    toy = GripperPlant(obj=make_object('toy', diameter=0.060))
    for plant in (ball, toy):
        run(plant, plant.model.max_pull, 2.0)
    assert toy.aperture > ball.aperture + 0.002


def test_current_rises_with_load_and_stall_current():
    plant = GripperPlant(obj='toy')
    _, free = plant.step(0.2, 0.5)
    run(plant, plant.model.max_pull, 2.0)
    _, stalled = plant.step(0.05, 1.0)
    assert stalled > 3 * free
    assert stalled == pytest.approx(12.0 / 10.9 + 0.08, rel=0.02)
    assert plant.tension == pytest.approx((stalled - 0.08) * plant.tension_per_amp(), rel=0.05)
    assert plant.tension_per_amp() == pytest.approx(35.0, rel=1e-3)


def test_bad_input():
    plant = GripperPlant()
    with pytest.raises(ValueError):
        plant.step(-0.1, 0.5)
    assert plant.step(0.0, float('nan')) == (0.0, 0.0)
    with pytest.raises(ValueError, match='unknown object'):
        make_object('anvil')


def test_board_fault_hooks():
    plant = GripperPlant()
    plant.stalled = True
    pos, amps = plant.step(0.1, 1.0)
    assert pos == 0.0 and amps == pytest.approx(12.0 / 10.9 + 0.08)
    plant.stalled, plant.driver_fault = False, True
    assert plant.step(0.1, 1.0) == (0.0, 0.0)
    plant.driver_fault = False
    free = GripperPlant()
    plant.external_load = 0.5
    plant.step(0.2, 0.8)
    free.step(0.2, 0.8)
    assert 0.0 < plant.position < free.position
    assert free.no_load_speed == pytest.approx(3386, rel=0.01)


def test_runs_on_the_mock_board_logic():
    """
    The plant as motor 3 of the driver's board logic (skipped without hedra_driver).

    Closing on the ball with the command leading the encoder by 0.6 mm of pull (as the
    behaviour does) never saturates the board's position loop, so no fault latches.
    """
    board = pytest.importorskip('hedra_driver.board')
    proto = pytest.importorskip('hedra_driver.protocol')
    from hedra_driver.plant import DCMotorPlant

    gripper = GripperPlant(obj='ball')
    logic = board.BoardLogic([DCMotorPlant() for _ in range(3)] + [gripper],
                             counts_per_rev=20, loop_hz=1000, now=0.0)

    def send(msg, now):
        return proto.decode(proto.FrameParser().feed(logic.handle(
            proto.Frame(msg.TYPE, 1, msg.pack()), now))[0])

    assert isinstance(send(proto.Enable(proto.mask_of([3])), 0.0), proto.Ack)
    lead = int(0.0006 * gripper.counts_per_metre)  # duty ~0.6 at the default kp 0.01
    status = None
    for k in range(1, 301):  # 3 s at 100 Hz
        target = status.motors[3].position + lead if status else lead
        status = send(proto.SetTargets((0, 0, 0, target)), 0.01 * k)
    motor = status.motors[3]
    assert motor.faults == 0 and motor.enabled
    assert gripper.obj.radius - 0.010 < gripper.aperture < gripper.obj.radius
    assert motor.current_ma > 300
