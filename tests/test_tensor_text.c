/* tensor/text.h: binary bytes found and named by line and column, JSON parsed strictly (the
 * whole text one value, duplicate keys refused at any depth, the line of a syntax error),
 * files that are not regular refused, size limits. */
#include "testutil.h"
#include "tensor/text.h"
#include "tensor/error.h"
#include <cjson/cJSON.h>
#include <unistd.h>

static void assert_msg(const char *a, const char *b) {
    const char *m = hg_error();
    if (!strstr(m, a) || (b && !strstr(m, b))) fail_msg("message \"%s\" lacks \"%s\" / \"%s\"", m, a, b ? b : "");
}

static void test_binary_bytes(void **state) {
    const char ok[] = "line one\r\n\tline two \xc3\xa9\n";
    assert_null(hg_find_binary(ok, sizeof ok - 1));
    OK_INT(hg_check_text("t", ok, sizeof ok - 1));
    const char nul[] = "a\nbc\0d\n";
    assert_ptr_equal(hg_find_binary(nul, sizeof nul - 1), nul + 4);
    assert_int_equal(hg_check_text("f.inp", nul, sizeof nul - 1), -1);
    assert_msg("f.inp:2: binary byte 0x00 (column 3)", NULL);
    const char esc[] = "x\x1b[31m", del[] = "ab\x7f", ff[] = "a\fb";
    assert_ptr_equal(hg_find_binary(esc, 6), esc + 1);
    assert_ptr_equal(hg_find_binary(del, 3), del + 2);
    assert_ptr_equal(hg_find_binary(ff, 3), ff + 1);
    /* only the n bytes given are looked at */
    assert_null(hg_find_binary(nul, 4));
}

static void test_json(void **state) {
    const char *good = "{\"a\": {\"b\": 1, \"c\": [1, {\"b\": 2}]}, \"b\": 3}\n\n";
    cJSON *j = OK_PTR(hg_json_parse("g.json", good, strlen(good)));
    cJSON_Delete(j);
    const char *dup_deep = "{\"a\": {\"b\": 1, \"c\": [1, {\"x\": 2, \"x\": 3}]}}";
    assert_null(hg_json_parse("d.json", dup_deep, strlen(dup_deep)));
    assert_msg("d.json", "\"x\" appears twice");
    const char *dup_top = "{\"z\": 1, \"a\": 2, \"z\": 3}";
    assert_null(hg_json_parse("t.json", dup_top, strlen(dup_top)));
    assert_msg("\"z\" appears twice", NULL);
    const char *syntax = "{\n  \"a\": 1,\n  \"b\": ]\n}";
    assert_null(hg_json_parse("s.json", syntax, strlen(syntax)));
    assert_msg("s.json:3: not valid JSON", NULL);
    const char *two = "{\"a\": 1}\n{\"b\": 2}";
    assert_null(hg_json_parse("two.json", two, strlen(two)));
    assert_msg("two.json:2: text after the JSON value", NULL);
    const char nul[] = "{\"a\": 1}\0{\"b\": 2}"; /* cJSON alone stops at the NUL */
    assert_null(hg_json_parse("n.json", nul, sizeof nul - 1));
    assert_msg("n.json:1: binary byte 0x00", NULL);
    /* a syntax error at a line's end: the excerpt stays on one line */
    const char *cut = "{\"a\": tru\n\"b\": 1}";
    assert_null(hg_json_parse("c.json", cut, strlen(cut)));
    assert_null(strchr(hg_error(), '\n'));
}

static void test_files(void **state) {
    assert_null(hg_read_file("/tmp", 100, NULL));
    assert_msg("/tmp: not a regular file", NULL);
    assert_null(hg_read_file("/nonexistent/x.json", 100, NULL));
    assert_msg("/nonexistent/x.json: cannot open", NULL);
    char path[64];
    snprintf(path, sizeof path, "/tmp/hg_test_text_%d.txt", (int)getpid());
    FILE *f = fopen(path, "wb");
    fwrite("{\"k\": 1}\0", 1, 9, f);
    fclose(f);
    size_t n = 0;
    char *s = OK_PTR(hg_read_file(path, 100, &n));
    assert_int_equal(n, 9);
    free(s);
    assert_null(hg_read_file(path, 8, NULL));
    assert_msg("9 bytes, more than the 8", NULL);
    assert_null(hg_read_text(path, 100, NULL));
    assert_msg(":1: binary byte 0x00 (column 9)", NULL);
    assert_null(hg_json_read(path, 100));
    assert_msg("binary byte 0x00", NULL);
    remove(path);
}

/* The published FNV-1a 64 test vectors (offset basis for "", then "a" and "foobar"), and the
 * one-line escaping of messages (tensor/error.h) that names such files. */
static void test_fingerprint_and_escaping(void **state) {
    assert_true(hg_fnv1a64("", 0) == 0xcbf29ce484222325ull);
    assert_true(hg_fnv1a64("a", 1) == 0xaf63dc4c8601ec8cull);
    assert_true(hg_fnv1a64("foobar", 6) == 0x85944171f73967e8ull);
    assert_true(hg_fnv1a64_from(hg_fnv1a64("foo", 3), "bar", 3) == 0x85944171f73967e8ull); /* in pieces */
    char buf[128] = {0};
    FILE *f = fmemopen(buf, sizeof buf - 1, "w");
    assert_non_null(f);
    hg_fput_escaped(f, "a\nb\tc\rd\x01" "e\x7f\xc3\xa9");
    fclose(f);
    assert_string_equal(buf, "a\\nb\\tc\\rd\\x01e\\x7f\xc3\xa9");
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_binary_bytes),
        cmocka_unit_test(test_json),
        cmocka_unit_test(test_files),
        cmocka_unit_test(test_fingerprint_and_escaping),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
