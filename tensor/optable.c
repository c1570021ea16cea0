/* The table of ops, built from ops.def; the static assert checks it has one entry per op.
 *
 * The backward rules are declared weak, so that each layer's library (tensor, nn, losses)
 * links on its own: a rule resolves to its definition whenever the op's family file is linked,
 * which it is whenever the op's forward is used. tests/test_tensor_optable.c links everything
 * and checks that no entry is left without a rule; hg_backward() fails loudly if one is. */
#include "tensor.h"
#include "op.h"

#define HG_OPDEF(id, name, arity, backward) \
    __attribute__((weak)) void backward(hg_ctx *c, hg_node *n);
#include "ops.def"
#undef HG_OPDEF

const hg_op_info hg_op_table[] = {
#define HG_OPDEF(id, name, arity, backward) {name, arity, backward},
#include "ops.def"
#include "op.h"
#undef HG_OPDEF
};

_Static_assert(sizeof hg_op_table / sizeof hg_op_table[0] == HG_OP_COUNT,
               "hg_op_table must have one entry per op in ops.def");
