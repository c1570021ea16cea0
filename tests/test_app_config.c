/* Run configuration: JSON round trip, flags, range and combination checks. */
#include "testutil.h"
#include "apps/valve/config.h"

static void test_json_round_trip(void **state) {
    valve_config a, b;
    valve_config_defaults(&a);
    /* words are stored zero-padded (as the parser and the presets write them), so that
     * configurations compare with memcmp whatever order their words were written in */
    memset(a.model, 0, sizeof a.model);
    memset(a.reg, 0, sizeof a.reg);
    strcpy(a.model, "gcn");
    strcpy(a.reg, "geo");
    a.seed = 18446744073709551557ull; /* needs all 64 bits */
    a.lambda = 0.125;
    char *json = OK_PTR(valve_config_to_json(&a));
    valve_config_defaults(&b);
    OK_INT(valve_config_from_json(&b, json, "test"));
    free(json);
    assert_memory_equal(&a, &b, sizeof a);
}

/* A word written over a longer one leaves no tail: the same settings reached through a
 * preset and a flag, or read from JSON, are the same bytes. */
static void test_words_zero_padded(void **state) {
    valve_config a, b;
    OK_INT(valve_config_preset(&a, "unet-bending")); /* reg "bending" */
    char *argv[] = {"train", "--reg", "geo", "--model", "gcn"};
    int i = 1;
    assert_int_equal(valve_config_flag(&a, 5, argv, &i), 1);
    i = 3;
    assert_int_equal(valve_config_flag(&a, 5, argv, &i), 1);
    char *json = OK_PTR(valve_config_to_json(&a));
    valve_config_defaults(&b); /* reg "warap" */
    OK_INT(valve_config_from_json(&b, json, "test"));
    free(json);
    assert_memory_equal(&a, &b, sizeof a);
}

static void test_flags(void **state) {
    valve_config c;
    valve_config_defaults(&c);
    char *argv[] = {"train", "--points-wall", "500", "--alpha_grad", "false", "--data", "x"};
    int i = 1;
    assert_int_equal(valve_config_flag(&c, 7, argv, &i), 1);
    assert_int_equal(i, 2);
    assert_int_equal(c.points_wall, 500);
    i = 3;
    assert_int_equal(valve_config_flag(&c, 7, argv, &i), 1);
    assert_false(c.alpha_grad);
    i = 5;
    assert_int_equal(valve_config_flag(&c, 7, argv, &i), 0); /* not a config flag */
    char *bad[] = {"train", "--lr", "fast"};
    i = 1;
    assert_int_equal(valve_config_flag(&c, 3, bad, &i), -1);
    assert_non_null(strstr(hg_error(), "lr takes a number"));
    char *range[] = {"train", "--dropout", "1.5"};
    i = 1;
    assert_int_equal(valve_config_flag(&c, 3, range, &i), -1);
    assert_non_null(strstr(hg_error(), "out of range"));
    char *missing[] = {"train", "--epochs"};
    i = 1;
    assert_int_equal(valve_config_flag(&c, 2, missing, &i), -1);
    assert_non_null(strstr(hg_error(), "needs a value"));
}

static void test_impossible_combinations(void **state) {
    valve_config c;
    valve_config_defaults(&c);
    OK_INT(valve_config_check(&c));
    strcpy(c.model, "gcn"); strcpy(c.reg, "bending");
    assert_int_equal(valve_config_check(&c), -1);
    assert_non_null(strstr(hg_error(), "bending"));
    valve_config_defaults(&c);
    c.image_size = 40;
    assert_int_equal(valve_config_check(&c), -1);
    assert_non_null(strstr(hg_error(), "multiple of 16"));
    assert_int_equal(valve_config_from_json(&c, "{\"speed\": 3}", "cfg.json"), -1);
    assert_non_null(strstr(hg_error(), "cfg.json: unknown setting 'speed'"));
    assert_int_equal(valve_config_from_json(&c, "[1,2", "cfg.json"), -1);
    assert_int_equal(valve_config_load(&c, "/nonexistent/cfg.json"), -1);
    assert_non_null(strstr(hg_error(), "/nonexistent/cfg.json"));
}

/* The step schedule: lr for the first lr_drop_step steps, then lr * lr_drop_factor (PyTorch's
 * MultiStepLR with one milestone, stepped after each optimizer step); and which changes of it
 * a resumed run may make. */
static void test_lr_schedule(void **state) {
    valve_config a, b;
    valve_config_defaults(&a);
    assert_true(a.lr_drop_step == 0); /* the paper's constant lr by default */
    assert_true(valve_config_lr(&a, 0) == 1e-4 && valve_config_lr(&a, 1000000) == 1e-4);
    a.lr_drop_step = 3000;
    a.lr_drop_factor = 0.25;
    assert_true(valve_config_lr(&a, 2999) == 1e-4);
    assert_true(valve_config_lr(&a, 3000) == 1e-4 * 0.25);
    assert_true(valve_config_lr(&a, 5000) == 1e-4 * 0.25);
    b = a;
    b.lr_drop_step = 0;                                /* constant */
    assert_true(valve_config_same_lr(&a, &b, 3000));  /* steps 0..2999 agree */
    assert_false(valve_config_same_lr(&a, &b, 3001));
    b.lr_drop_step = 3500;
    assert_true(valve_config_same_lr(&a, &b, 3000));
    assert_false(valve_config_same_lr(&a, &b, 3200));
    b.lr_drop_step = 3000;
    assert_true(valve_config_same_lr(&a, &b, 4000));
    b.lr_drop_factor = 0.5;
    assert_false(valve_config_same_lr(&a, &b, 4000));
    b.lr_drop_factor = 1; /* a "drop" by 1 is no drop */
    assert_true(valve_config_same_lr(&b, &(valve_config){.lr = 1e-4}, 4000));
    b = a;
    b.lr = 2e-4;
    assert_false(valve_config_same_lr(&a, &b, 1));
    assert_true(valve_config_same_lr(&a, &b, 0));
    char *bad[] = {"train", "--lr-drop-factor", "2"};
    int i = 1;
    assert_int_equal(valve_config_flag(&a, 3, bad, &i), -1);
    assert_non_null(strstr(hg_error(), "out of range"));
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_json_round_trip),
        cmocka_unit_test(test_words_zero_padded),
        cmocka_unit_test(test_flags),
        cmocka_unit_test(test_impossible_combinations),
        cmocka_unit_test(test_lr_schedule),
    };
    return cmocka_run_group_tests_name("app_config", tests, NULL, NULL);
}
