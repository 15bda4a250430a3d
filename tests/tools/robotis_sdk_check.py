"""Drives a (virtual) AX-18A bus with ROBOTIS's own DynamixelSDK, as a lab's
existing scripts would, and checks every answer against what real servos
give. Usage: robotis_sdk_check.py PORT SERVOS. Prints "ok" and exits 0 when
the bus could not be told from servos; exits 1 naming the first mismatch.
"""

import sys
import time

from dynamixel_sdk import (
    COMM_SUCCESS,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
    DXL_LOBYTE,
    DXL_HIBYTE,
)

ADDR_MODEL, ADDR_ID, ADDR_TORQUE, ADDR_LED = 0, 3, 24, 25
ADDR_GOAL, ADDR_SPEED, ADDR_PRESENT, ADDR_MOVING = 30, 32, 36, 46
RANGE_ERROR, ANGLE_LIMIT_ERROR = 0x08, 0x02


def check(condition, what):
    if not condition:
        print(f"mismatch: {what}")
        sys.exit(1)


def main():
    port_name, servos = sys.argv[1], int(sys.argv[2])
    port = PortHandler(port_name)
    check(port.openPort(), f"open {port_name}")
    check(port.setBaudRate(1000000), "set baud rate")
    packet = PacketHandler(1.0)
    ids = list(range(1, servos + 1))

    # Ping: every configured servo answers with model 18; the next ID is silent.
    for dxl_id in ids:
        model, result, error = packet.ping(port, dxl_id)
        check(result == COMM_SUCCESS, f"ping {dxl_id}: {packet.getTxRxResult(result)}")
        check(error == 0, f"ping {dxl_id} error byte {error}")
        check(model == 18, f"servo {dxl_id} model {model}")
    _, result, _ = packet.ping(port, servos + 1)
    check(result != COMM_SUCCESS, f"an absent servo {servos + 1} answered a ping")

    # Reads of the control table.
    for dxl_id in ids:
        value, result, error = packet.read1ByteTxRx(port, dxl_id, ADDR_ID)
        check((value, result, error) == (dxl_id, COMM_SUCCESS, 0), f"read ID of {dxl_id}")
        value, result, error = packet.read2ByteTxRx(port, dxl_id, ADDR_PRESENT)
        check((value, result, error) == (512, COMM_SUCCESS, 0), f"present position {value}")

    # Writes: torque on, LED on, each with a status packet.
    for dxl_id in ids:
        result, error = packet.write1ByteTxRx(port, dxl_id, ADDR_TORQUE, 1)
        check((result, error) == (COMM_SUCCESS, 0), f"torque on {dxl_id}")
        result, error = packet.write1ByteTxRx(port, dxl_id, ADDR_LED, 1)
        check((result, error) == (COMM_SUCCESS, 0), f"LED on {dxl_id}")

    # One SYNC_WRITE of goal position and moving speed for all servos.
    group = GroupSyncWrite(port, packet, ADDR_GOAL, 4)
    goals = {dxl_id: 400 + 60 * dxl_id for dxl_id in ids}
    speed = 300
    for dxl_id, goal in goals.items():
        data = [DXL_LOBYTE(goal), DXL_HIBYTE(goal), DXL_LOBYTE(speed), DXL_HIBYTE(speed)]
        check(group.addParam(dxl_id, data), f"sync write param {dxl_id}")
    check(group.txPacket() == COMM_SUCCESS, "sync write")

    # They move, at the moving speed, and stop at the goals.
    deadline = time.time() + 3.0
    while True:
        positions = {}
        for dxl_id in ids:
            value, result, error = packet.read2ByteTxRx(port, dxl_id, ADDR_PRESENT)
            check(result == COMM_SUCCESS and error == 0, f"present position of {dxl_id}")
            positions[dxl_id] = value
        if positions == goals:
            break
        check(time.time() < deadline, f"servos did not reach {goals}: at {positions}")
        time.sleep(0.02)
    for dxl_id in ids:
        value, result, _ = packet.read1ByteTxRx(port, dxl_id, ADDR_MOVING)
        check((value, result) == (0, COMM_SUCCESS), f"servo {dxl_id} still moving")

    # Bad values get the range error bit, and change nothing.
    result, error = packet.write2ByteTxRx(port, 1, ADDR_GOAL, 2000)
    check(result == COMM_SUCCESS and error & RANGE_ERROR, f"goal 2000 gave error {error}")
    check(packet.getRxPacketError(error) != "", "the SDK names the error")
    value, _, _ = packet.read2ByteTxRx(port, 1, ADDR_GOAL)
    check(value == goals[1], f"goal changed to {value} by a bad write")

    # REG_WRITE waits for ACTION.
    result, error = packet.regWriteTxRx(port, 1, ADDR_GOAL, 2, [0x00, 0x02])
    check((result, error) == (COMM_SUCCESS, 0), "reg write")
    value, _, _ = packet.read2ByteTxRx(port, 1, ADDR_GOAL)
    check(value == goals[1], "a registered write took effect before ACTION")
    check(packet.action(port, 1) == COMM_SUCCESS, "action")
    time.sleep(0.01)
    value, _, _ = packet.read2ByteTxRx(port, 1, ADDR_GOAL)
    check(value == 512, f"ACTION did not apply the registered goal ({value})")

    # Torque off for all, by broadcast write (no reply expected).
    packet.write1ByteTxOnly(port, 254, ADDR_TORQUE, 0)
    for dxl_id in ids:
        value, result, _ = packet.read1ByteTxRx(port, dxl_id, ADDR_TORQUE)
        check((value, result) == (0, COMM_SUCCESS), f"torque still on at {dxl_id}")

    port.closePort()
    print("ok")


if __name__ == "__main__":
    main()
