/* Error reporting without aborting: a failing call returns NULL (or a negative code) and leaves
 * a one-line message in a thread-local buffer. Ops given a NULL input return NULL without
 * touching the message, so a chain of ops can be checked once at its end. */
#ifndef HG_ERROR_H
#define HG_ERROR_H
#include <stdio.h>

#if defined(__GNUC__)
#define HG_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define HG_PRINTF(a, b)
#endif

/* Set the message (printf-style); always returns -1 so `return hg_fail(...)` reads well. */
int hg_fail(const char *fmt, ...) HG_PRINTF(1, 2);
/* The last message, or "" when none. */
const char *hg_error(void);
void hg_clear_error(void);
/* s on f as one line of a message: control characters (a newline or escape in a file name)
 * shown escaped (\n, \t, \r, \xHH), so a message stays one line whatever the paths. */
void hg_fput_escaped(FILE *f, const char *s);

#endif
