/* proto_nodes.c - the node table of the cpgwalk bus: joint names and limits (see proto.h). */
#include "proto.h"

typedef struct {
    const char *name;
    int16_t lo, hi; /* 1e-4 rad */
} proto_joint_t;

/* SimSpark type-0 NAO hinge limits (rcssserver3d 0.7.3 nao*.rsg, transcribed in
 * sim/reference/nao_model.json), in degrees converted to 1e-4 rad and rounded inwards,
 * so a target inside these bounds is inside the joint's true range. Must equal the [min, max] of
 * SERVO_CMD_*.target and CTRL_TEACH.teach_* in cpgwalk.dbc (tests/bus/test_codec.py checks). */
static const proto_joint_t proto_joints[PROTO_N_SERVOS] = {
    {"hj1", -20943, 20943},  /* head yaw      -120..120 deg */
    {"hj2", -7853, 7853},    /* head pitch     -45..45 */
    {"raj1", -20943, 20943}, /* right shoulder pitch -120..120 */
    {"raj2", -16580, 174},   /* right shoulder roll  -95..1 */
    {"raj3", -20943, 20943}, /* right elbow yaw      -120..120 */
    {"raj4", -174, 15707},   /* right elbow roll     -1..90 */
    {"laj1", -20943, 20943},
    {"laj2", -174, 16580},   /* -1..95 */
    {"laj3", -20943, 20943},
    {"laj4", -15707, 174},   /* -90..1 */
    {"rlj1", -15707, 174},   /* right hip yaw-pitch  -90..1 */
    {"rlj2", -7853, 4363},   /* right hip roll       -45..25 */
    {"rlj3", -4363, 17453},  /* right hip pitch      -25..100 */
    {"rlj4", -22689, 174},   /* right knee           -130..1 */
    {"rlj5", -7853, 13089},  /* right ankle pitch    -45..75 */
    {"rlj6", -4363, 7853},   /* right ankle roll     -25..45 */
    {"llj1", -15707, 174},
    {"llj2", -4363, 7853},   /* -25..45 */
    {"llj3", -4363, 17453},
    {"llj4", -22689, 174},
    {"llj5", -7853, 13089},
    {"llj6", -7853, 4363},   /* -45..25 */
};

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
