/* proto_nodes.c - the node table of the cpgwalk bus: joint names and limits (see proto.h). */
#include "proto.h"
#include "proto_robot.h"

typedef struct {
    const char *name;
    int16_t lo, hi; /* 1e-4 rad */
} proto_joint_t;

/* The SimSpark type-0 NAO's hinge limits in 1e-4 rad, from the one joint table sim/base/robot.py
 * via the generated proto_robot.h (python -m sim.base.gen_c). They equal the [min, max] of
 * SERVO_CMD_*.target and CTRL_TEACH.teach_* in cpgwalk.dbc (tests/fwbus/test_codec.py checks). */
static const proto_joint_t proto_joints[PROTO_N_SERVOS] = PROTO_JOINT_TABLE_INIT;

const char *proto_joint_name(unsigned joint)
{
    return joint < PROTO_N_SERVOS ? proto_joints[joint].name : (const char *)0;
}

static int proto_streq(const char *a, const char *b)
{
    while (*a != '\0' && *a == *b) {
        a++;
        b++;
    }
    return *a == *b;
}

int proto_joint_index(const char *name)
{
    unsigned j;
    if (name == (const char *)0)
        return -1;
    for (j = 0; j < PROTO_N_SERVOS; j++)
        if (proto_streq(name, proto_joints[j].name))
            return (int)j;
    return -1;
}

int16_t proto_joint_lo(unsigned joint)
{
    return joint < PROTO_N_SERVOS ? proto_joints[joint].lo : 0;
}

int16_t proto_joint_hi(unsigned joint)
{
    return joint < PROTO_N_SERVOS ? proto_joints[joint].hi : 0;
}

int proto_node_known(unsigned node)
{
    return (node >= PROTO_NODE_SERVO_FIRST && node <= PROTO_NODE_FOOT_L) || node == PROTO_NODE_CTRL;
}
