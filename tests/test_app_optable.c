/* The table of ops is complete: linked with every object of every layer, each op has a name,
 * a unique one, and a backward rule (the rules are weak references, see tensor/optable.c). */
#include "testutil.h"
#include "tensor/op.h"

static void test_every_op_has_a_rule(void **state) {
    for (int i = 0; i < HG_OP_COUNT; i++) {
        const hg_op_info *op = &hg_op_table[i];
        assert_non_null(op->name);
        if (!op->backward) fail_msg("op %s: its backward rule is not defined anywhere", op->name);
        for (int j = 0; j < i; j++)
            if (!strcmp(op->name, hg_op_table[j].name)) fail_msg("op name %s is used twice", op->name);
        assert_true(op->arity >= -1 && op->arity <= 8);
    }
}

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_every_op_has_a_rule)};
    return cmocka_run_group_tests_name("app_optable", tests, NULL, NULL);
}
