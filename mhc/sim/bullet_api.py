"""PyBullet's C API called from numba: a world's state reads, torque sends, steps, ground contacts and resets for
all its humanoids in one compiled call each (mhc.sim.stable_pd.substeps_of_arrays runs a control step's substeps in
one), where PyBullet's Python functions cost a call (and a tuple of tuples built) per humanoid.

pybullet's module exports its C API (the b3... functions of PhysicsClientC_API.h) but not the handle of a client
it connected: that sits in its static table `sPhysicsClients1`, indexed by client id, which this module finds by
name in the module's ELF symbol table (pybullet's Linux wheels ship it unstripped). Where it is not found (another
platform, a stripped build) or disagrees with PyBullet, `client_calls` returns None (BulletWorld also checks its
first read against PyBullet's) and BulletWorld keeps PyBullet's Python calls; MHC_BULLET_CALLS=python forces those.
Both give the same numbers bit for bit (the same commands reach the same server; tests/sim/test_bullet_api.py
steps one world each way).

A read asks once per humanoid for the actual state (base position, orientation and velocities, and every joint's
position and velocity, where PyBullet's getBasePositionAndOrientation, getBaseVelocity and getJointStatesMultiDof
ask three times); a send sets each DoF's torque in one TORQUE_CONTROL command, as setJointMotorControlMultiDofArray
does; a reset sends a humanoid one pose command with what resetBasePositionAndOrientation, resetBaseVelocity and
resetJointStatesMultiDof send in three. Functions are passed to the loops as addresses and called through
`_c_call`, so the compiled loops hold no process-specific address and stay cacheable.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import struct
from functools import cache

import numpy as np
import pybullet as p
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from mhc.jit import compiled

CALLS_VARIABLE = "MHC_BULLET_CALLS"  # "python": PyBullet's Python calls even where the C API is reachable
_FUNCTIONS = ("b3RequestActualStateCommandInit", "b3SubmitClientCommandAndWaitStatus", "b3GetStatusActualState",
              "b3JointControlCommandInit2", "b3JointControlSetDesiredForceTorque", "b3InitStepSimulationCommand",
              "b3InitRequestContactPointInformation", "b3SetContactFilterBodyA", "b3GetContactPointInformation",
              "b3GetStatusType", "b3CreatePoseCommandInit", "b3CreatePoseCommandSetBasePosition",
              "b3CreatePoseCommandSetBaseOrientation", "b3CreatePoseCommandSetBaseLinearVelocity",
              "b3CreatePoseCommandSetBaseAngularVelocity", "b3CreatePoseCommandSetJointPositionMultiDof",
              "b3CreatePoseCommandSetJointVelocityMultiDof", "b3GetNumBodies", "b3CanSubmitCommand")  # fmt: skip
# their positions in the address array the loops take (the last two are called from Python only)
_ACTUAL_STATE, _SUBMIT, _GET_ACTUAL_STATE, _CONTROL, _SET_TORQUE, _STEP, _CONTACTS, _FILTER_A, _GET_CONTACTS, _TYPE = (
    range(10))  # fmt: skip
_POSE, _POSE_POSITION, _POSE_ORIENTATION, _POSE_LINEAR, _POSE_ANGULAR, _POSE_JOINT_POSITION, _POSE_JOINT_VELOCITY = (
    range(10, 17))  # fmt: skip
# b3ContactPointData: five ints, then doubles (positions on A and B, normal, distance, normal force, friction);
# where the ids sit, and the record sizes of pybullet versions with and without the friction fields
_BODY_B, _LINK_B, _RECORD_SIZES = 8, 16, (176, 112)
_CLIENTS = "sPhysicsClients1"

_LLVM = {"p": ir.IntType(8).as_pointer(), "i": ir.IntType(32), "d": ir.DoubleType(), "v": ir.VoidType()}
_NUMBA = {"p": types.int64, "i": types.int32, "d": types.float64, "v": types.none}


def _c_call(signature: str):
    """An intrinsic call(address, args) calling the C function at `address` (int64) with the tuple `args`.
    signature: the return type's code, then each argument's: p a pointer (passed as int64), i an int (passed as
    int64, truncated), d a double; v (a return only) void."""
    returns, takes = signature[0], signature[1:]

    @intrinsic
    def call(typingctx, address, args):
        def codegen(context, builder, sig, values):
            function = ir.FunctionType(_LLVM[returns], [_LLVM[code] for code in takes])
            pointer = builder.inttoptr(values[0], function.as_pointer())
            passed = []
            for k, code in enumerate(takes):
                value = builder.extract_value(values[1], k)
                if code == "p":
                    value = builder.inttoptr(value, _LLVM["p"])
                elif code == "i":
                    value = builder.trunc(value, _LLVM["i"])
                passed.append(value)
            result = builder.call(pointer, passed)
            if returns == "v":
                return context.get_dummy_value()
            return builder.ptrtoint(result, ir.IntType(64)) if returns == "p" else result

        return _NUMBA[returns](types.int64, args), codegen

    return call


@intrinsic
def _load_double(typingctx, address):
    """The double at `address` (int64)."""

    def codegen(context, builder, sig, values):
        return builder.load(builder.inttoptr(values[0], _LLVM["d"].as_pointer()))

    return types.float64(types.int64), codegen


_ptr_of_int = _c_call("ppi")  # b3RequestActualStateCommandInit
_ptr_of_2ptr = _c_call("ppp")  # b3SubmitClientCommandAndWaitStatus
_int_of_8ptr = _c_call("ipppppppp")  # b3GetStatusActualState
_ptr_of_ptr_2int = _c_call("ppii")  # b3JointControlCommandInit2
_int_of_ptr_int_double = _c_call("ipid")  # b3JointControlSetDesiredForceTorque
_ptr_of_ptr = _c_call("pp")  # b3InitStepSimulationCommand, b3InitRequestContactPointInformation
_void_of_ptr_int = _c_call("vpi")  # b3SetContactFilterBodyA
_int_of_ptr = _c_call("ip")  # b3GetStatusType
_void_of_2ptr = _c_call("vpp")  # b3GetContactPointInformation
_int_of_ptr_3double = _c_call("ipddd")  # b3CreatePoseCommandSetBasePosition
_int_of_ptr_4double = _c_call("ipdddd")  # b3CreatePoseCommandSetBaseOrientation
_int_of_2ptr = _c_call("ipp")  # b3CreatePoseCommandSetBaseLinearVelocity, b3CreatePoseCommandSetBaseAngularVelocity
_int_of_2ptr_int_ptr_int = _c_call("ippipi")  # b3CreatePoseCommandSetJoint{Position,Velocity}MultiDof


@intrinsic
def _load_int(typingctx, address):
    """The 32-bit int at `address` (int64), as int64."""

    def codegen(context, builder, sig, values):
        value = builder.load(builder.inttoptr(values[0], _LLVM["i"].as_pointer()))
        return builder.sext(value, ir.IntType(64))

    return types.int64(types.int64), codegen


@compiled
def read_states(fns, handle, bodies, rows, q_cols, u_cols, base, positions, velocities, outs):
    """The actual state of humanoids `rows` (their body ids: bodies[rows]) into their rows of base (N, 13) (COM
    position, quaternion, COM velocity, angular velocity), positions (N, W) (q at q_cols) and velocities (N, 28)
    (u at u_cols). outs: int64 scratch (8,), the C call's out-parameters. Returns 0, or k + 1 for the first
    rows[k] PyBullet gave no such state of."""
    for k in range(rows.shape[0]):
        i = rows[k]
        body = bodies[i]
        command = _ptr_of_int(fns[_ACTUAL_STATE], (handle, body))
        status = _ptr_of_2ptr(fns[_SUBMIT], (handle, command))
        if status == 0:
            return k + 1
        outs[:] = 0
        at = outs.ctypes.data
        ok = _int_of_8ptr(fns[_GET_ACTUAL_STATE], (status, at, at + 8, at + 16, at + 24, at + 32, at + 40, at + 48))
        # the three ints share 8-byte slots: little-endian, each one's value is its slot's low half
        if ok == 0 or (outs[0] & 0xFFFFFFFF) != body or (outs[1] & 0xFFFFFFFF) != 7 + q_cols.shape[0]:
            return k + 1
        q, u = outs[4], outs[5]
        for m in range(7):
            base[i, m] = _load_double(q + 8 * m)
        for m in range(6):
            base[i, 7 + m] = _load_double(u + 8 * m)
        for m in range(q_cols.shape[0]):
            positions[i, m] = _load_double(q + 8 * q_cols[m])
        for m in range(u_cols.shape[0]):
            velocities[i, m] = _load_double(u + 8 * u_cols[m])
    return 0


@compiled
def send_torques(fns, handle, bodies, u_cols, torque_mode, torques):
    """Torques (N, 28) for each humanoid's DoFs (u at u_cols), one TORQUE_CONTROL command a humanoid."""
    for n in range(torques.shape[0]):
        command = _ptr_of_ptr_2int(fns[_CONTROL], (handle, bodies[n], torque_mode))
        for m in range(u_cols.shape[0]):
            _int_of_ptr_int_double(fns[_SET_TORQUE], (command, u_cols[m], torques[n, m]))
        _ptr_of_2ptr(fns[_SUBMIT], (handle, command))


@compiled
def ground_contacts(fns, handle, plane, done, record_size, row_of_body, body_of_link, info, out):
    """Which bodies touch `plane`: out[row, body] set True for each contact of the plane (PyBullet gives the plane
    as A) with a humanoid's link; row_of_body: a body id's row (-1: none), body_of_link: a link's body (at link +
    1). info: int64 scratch (2,), b3ContactInformation. done: the status type of a contact request answered.
    Returns the number of contacts, or -1 where the request was not answered."""
    command = _ptr_of_ptr(fns[_CONTACTS], (handle,))
    _void_of_ptr_int(fns[_FILTER_A], (command, plane))
    status = _ptr_of_2ptr(fns[_SUBMIT], (handle, command))
    if status == 0 or _int_of_ptr(fns[_TYPE], (status,)) != done:
        return -1
    info[:] = 0
    _void_of_2ptr(fns[_GET_CONTACTS], (handle, info.ctypes.data))
    count, records = info[0] & 0xFFFFFFFF, info[1]
    for k in range(count):
        at = records + k * record_size
        body, link = _load_int(at + _BODY_B), _load_int(at + _LINK_B)
        if 0 <= body < row_of_body.shape[0] and row_of_body[body] >= 0 and 0 <= link + 1 < body_of_link.shape[0]:
            out[row_of_body[body], body_of_link[link + 1]] = True
    return count


@compiled
def reset_bodies(fns, handle, bodies, table, velocities, joints, position_slices, velocity_slices):
    """Put humanoid k (body id bodies[k]) in row k of table (K, 13 + W) float64: its base's position, orientation,
    linear and angular velocity, then joint m's position at 13 + position_slices[m] (start, end), with row k of
    velocities (K, 28) float64 (joint m's at velocity_slices[m]). Both C-contiguous. Each humanoid gets one pose
    command with all that PyBullet's resetBasePositionAndOrientation, resetBaseVelocity and resetJointStatesMultiDof
    send in three (which leaves PyBullet in the same state bit for bit, tests/sim/test_bullet_api.py; three
    commands cost ~12 us more a humanoid here). Returns 0, or k + 1 for the first humanoid whose command was not
    answered."""
    for k in range(bodies.shape[0]):
        body = bodies[k]
        row, vel = table.ctypes.data + 8 * k * table.shape[1], velocities.ctypes.data + 8 * k * velocities.shape[1]
        command = _ptr_of_int(fns[_POSE], (handle, body))
        _int_of_ptr_3double(fns[_POSE_POSITION], (command, table[k, 0], table[k, 1], table[k, 2]))
        _int_of_ptr_4double(fns[_POSE_ORIENTATION], (command, table[k, 3], table[k, 4], table[k, 5], table[k, 6]))
        _int_of_2ptr(fns[_POSE_LINEAR], (command, row + 8 * 7))
        _int_of_2ptr(fns[_POSE_ANGULAR], (command, row + 8 * 10))
        for m in range(joints.shape[0]):
            a, b = position_slices[m, 0], position_slices[m, 1]
            _int_of_2ptr_int_ptr_int(fns[_POSE_JOINT_POSITION], (handle, command, joints[m], row + 8 * (13 + a), b - a))
            c, d = velocity_slices[m, 0], velocity_slices[m, 1]
            _int_of_2ptr_int_ptr_int(fns[_POSE_JOINT_VELOCITY], (handle, command, joints[m], vel + 8 * c, d - c))
        if _ptr_of_2ptr(fns[_SUBMIT], (handle, command)) == 0:
            return k + 1
    return 0


@compiled
def step(fns, handle):
    """One stepSimulation."""
    _ptr_of_2ptr(fns[_SUBMIT], (handle, _ptr_of_ptr(fns[_STEP], (handle,))))


class BulletCalls:
    """The C API of one PyBullet client: what the loops above take. contacts: (record size, the status type of an
    answered contact request) as measured in this process (`_contact_records`), None where they were not found
    (the world then asks PyBullet's Python call for contacts)."""

    def __init__(self, handle: int, functions: np.ndarray, contacts: tuple[int, int] | None):
        self.handle, self.functions, self.contacts = handle, functions, contacts


def client_calls(client: int) -> BulletCalls | None:
    """The C API of pybullet client `client`, or None where it cannot be reached (see the module docstring) or
    MHC_BULLET_CALLS is "python"."""
    handle = _checked_handle(client)
    return None if handle is None else BulletCalls(handle, _addresses(_library()[0]), _contact_records())


def reachable() -> bool:
    """Whether this process reaches PyBullet's C API (a scratch client's; MHC_BULLET_CALLS honoured), for reports;
    without measuring the contact records, which a report does not need (~25 ms)."""
    client = p.connect(p.DIRECT)
    try:
        return _checked_handle(client) is not None
    finally:
        p.disconnect(client)


def _checked_handle(client: int) -> int | None:
    """Client `client`'s handle where the C API is to be used: MHC_BULLET_CALLS is not "python", the table is found
    and the handle's client holds the bodies PyBullet's client of that id holds."""
    if os.environ.get(CALLS_VARIABLE, "").lower() == "python":
        return None
    handle = _handle(client)  # None where the library or its table is not found
    if handle is None or _library()[0].b3GetNumBodies(handle) != p.getNumBodies(physicsClientId=client):
        return None
    return handle


def _handle(client: int) -> int | None:
    """Client `client`'s handle in pybullet's table, where the table is found and the handle takes commands."""
    found = _library()
    if found is None:
        return None
    library, table, slots = found
    handle = ctypes.c_void_p.from_address(table + 8 * client).value if 0 <= client < slots else None
    return handle if handle and library.b3CanSubmitCommand(handle) == 1 else None


def _addresses(library: ctypes.CDLL) -> np.ndarray:
    """The loops' functions' addresses, in _FUNCTIONS' order."""
    loops = _FUNCTIONS[: _POSE_JOINT_VELOCITY + 1]
    return np.array([ctypes.cast(getattr(library, name), ctypes.c_void_p).value for name in loops], dtype=np.int64)


@cache
def _contact_records() -> tuple[int, int] | None:
    """(record size, answered status type) of this pybullet's contact reports, found once a process: in a scratch
    client, a box resting on a plane (several contact points), each record size is tried until the C API's records
    give the ids and links PyBullet's getContactPoints gives. None where none does."""
    client = p.connect(p.DIRECT)
    try:
        handle = _handle(client)
        if handle is None:
            return None
        plane = p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client),
                                  physicsClientId=client)  # fmt: skip
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 0.2, 0.1], physicsClientId=client)
        body = p.createMultiBody(1.0, box, basePosition=[0, 0, 0.099], physicsClientId=client)
        for _ in range(10):  # a plane-convex pair adds a contact point a step
            p.stepSimulation(physicsClientId=client)
        theirs = [(c[2], c[4]) for c in p.getContactPoints(bodyA=plane, physicsClientId=client)]
        library = _library()[0]
        command = library.b3InitRequestContactPointInformation(handle)
        library.b3SetContactFilterBodyA(command, plane)
        done = library.b3GetStatusType(library.b3SubmitClientCommandAndWaitStatus(handle, command))
        info = np.zeros(2, dtype=np.int64)
        library.b3GetContactPointInformation(handle, info.ctypes.data)
        count, records = int(info[0] & 0xFFFFFFFF), int(info[1])
        if len(theirs) < 2 or count != len(theirs) or not records or set(theirs) != {(body, -1)}:
            return None
        for size in _RECORD_SIZES:
            ours = [(ctypes.c_int.from_address(records + k * size + _BODY_B).value,
                     ctypes.c_int.from_address(records + k * size + _LINK_B).value,
                     ctypes.c_int.from_address(records + k * size + 4).value) for k in range(count)]  # fmt: skip
            if all(o == (b, link, plane) for o, (b, link) in zip(ours, theirs, strict=True)):
                return size, done
        return None
    finally:
        p.disconnect(client)


@cache
def _library() -> tuple[ctypes.CDLL, int, int] | None:
    """pybullet's module as a C library (the loaded one), its client table's address and slots; None where the
    table's symbol is not found."""
    path = p.__file__
    try:
        symbols = _elf_symbols(path, (_CLIENTS, _FUNCTIONS[0]))
        library = ctypes.CDLL(path)
    except (OSError, ValueError, struct.error):
        return None
    if set(symbols) != {_CLIENTS, _FUNCTIONS[0]}:
        return None
    void = ctypes.c_void_p
    for name, (restype, argtypes) in {"b3CanSubmitCommand": (ctypes.c_int, [void]),
                                      "b3GetNumBodies": (ctypes.c_int, [void]),
                                      "b3InitRequestContactPointInformation": (void, [void]),
                                      "b3SetContactFilterBodyA": (None, [void, ctypes.c_int]),
                                      "b3SubmitClientCommandAndWaitStatus": (void, [void, void]),
                                      "b3GetStatusType": (ctypes.c_int, [void]),
                                      "b3GetContactPointInformation": (None, [void, void])}.items():  # fmt: skip
        getattr(library, name).restype, getattr(library, name).argtypes = restype, argtypes
    loaded = ctypes.cast(getattr(library, _FUNCTIONS[0]), ctypes.c_void_p).value
    base = loaded - symbols[_FUNCTIONS[0]][0]  # where the module was loaded
    if base % 4096:
        return None
    address, size = symbols[_CLIENTS]
    return library, base + address, size // 8


def _elf_symbols(path: str, names: tuple[str, ...]) -> dict[str, tuple[int, int]]:
    """{name: (value, size)} of the named symbols in an ELF64 little-endian file's symbol table (.symtab); {} where
    it has none. ValueError where the file is not such an ELF file."""
    with open(path, "rb") as f:
        if f.read(6) != b"\x7fELF\x02\x01":
            raise ValueError(f"{path}: not a 64-bit little-endian ELF file")
        # mapped, not read: pybullet's module is ~140 MB with its debug information, of which only the section
        # table, the symbols and their names are touched (reading it all took ~0.2 s a process)
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return _symbols_in(data, names)


def _symbols_in(data, names: tuple[str, ...]) -> dict[str, tuple[int, int]]:
    """_elf_symbols of an ELF64 little-endian file's bytes (a buffer)."""
    (section_table,) = struct.unpack_from("<Q", data, 0x28)
    (count,) = struct.unpack_from("<H", data, 0x3C)
    sections = np.frombuffer(data, dtype=_SECTION, count=count, offset=section_table)
    tables = sections[sections["type"] == 2]  # SHT_SYMTAB
    if not len(tables):
        return {}
    table, strings = tables[0], sections[tables[0]["link"]]
    entries = np.frombuffer(data, dtype=_SYMBOL, count=int(table["size"]) // _SYMBOL.itemsize,
                            offset=int(table["offset"]))  # fmt: skip
    start = int(strings["offset"])
    text = bytes(data[start : start + int(strings["size"])])
    found = {}
    for name in names:
        key = b"\0" + name.encode() + b"\0"  # a whole name in the string table, found without scanning every symbol
        at = text.find(key)
        while at >= 0 and name not in found:
            hits = entries[entries["name"] == at + 1]
            if len(hits):
                found[name] = (int(hits[0]["value"]), int(hits[0]["size"]))
            at = text.find(key, at + 1)
    return found  # the views of the mapping die with this call, before the mapping closes


_SECTION = np.dtype([("name", "<u4"), ("type", "<u4"), ("flags", "<u8"), ("address", "<u8"), ("offset", "<u8"),
                     ("size", "<u8"), ("link", "<u4"), ("info", "<u4"), ("align", "<u8"), ("entry_size", "<u8")])  # fmt: skip
_SYMBOL = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("section", "<u2"), ("value", "<u8"),
                    ("size", "<u8")])  # fmt: skip
