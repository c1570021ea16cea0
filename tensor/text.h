/* Text and JSON files written by other programs, read defensively: the whole file in memory
 * (regular files only, a size limit), binary bytes refused with file:line, JSON parsed
 * strictly (the whole text one value, duplicate keys refused, the line of a syntax error).
 * Every message names the file (or `what`, for text that did not come from a file). */
#ifndef HG_TEXT_H
#define HG_TEXT_H
#include <stddef.h>
#include <stdint.h>

struct cJSON;

/* The whole regular file, NUL-terminated (malloc'd), its length in *size (may be NULL).
 * Directories, devices and FIFOs are refused, and files over max_bytes. NULL + hg_error. */
char *hg_read_file(const char *path, size_t max_bytes, size_t *size);
/* The first byte of [s, s + n) that no text file holds: a control character other than tab,
 * line feed and carriage return (NUL included), or DEL; NULL when there is none. Bytes >= 0x80
 * (UTF-8, Latin-1) are text. */
const char *hg_find_binary(const char *s, size_t n);
/* 0, or -1 with "<what>:<line>: binary byte 0x.. (column c): not a text file". */
int hg_check_text(const char *what, const char *s, size_t n);
/* That message for the byte at `at` of the text starting at s; returns -1. */
int hg_fail_binary(const char *what, const char *s, const char *at);
/* 1-based line of position `at` in the text starting at s. */
int64_t hg_line_of(const char *s, const char *at);
/* hg_read_file + hg_check_text. */
char *hg_read_text(const char *path, size_t max_bytes, size_t *size);

/* FNV-1a (64-bit) of n bytes: a content fingerprint (not a cryptographic hash). */
uint64_t hg_fnv1a64(const void *bytes, size_t n);
/* The same continued from state h (hg_fnv1a64 starts from the offset basis
 * 14695981039346656037): hash data in pieces, or from another starting value. */
uint64_t hg_fnv1a64_from(uint64_t h, const void *bytes, size_t n);

/* Parse n bytes of JSON: the whole text must be one value (blanks around it allowed), no
 * binary bytes, no object naming a key twice at any depth (readers disagree on which one
 * counts: cJSON the first, Python the last). NULL + "<what>:<line>: ..." on failure. */
struct cJSON *hg_json_parse(const char *what, const char *text, size_t n);
/* hg_read_file + hg_json_parse. */
struct cJSON *hg_json_read(const char *path, size_t max_bytes);
/* A key that appears twice in one object of j (at any depth), or NULL. */
const char *hg_json_duplicate_key(const struct cJSON *j);

#endif
