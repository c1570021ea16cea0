#include "error.h"
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

static _Thread_local char message[1024];

int hg_fail(const char *fmt, ...) {
    /* Format into a temporary first: callers often wrap the previous message,
     * hg_fail("reading %s: %s", path, hg_error()), and vsnprintf must not read what it writes. */
    char tmp[sizeof message];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(tmp, sizeof tmp, fmt, ap);
    va_end(ap);
    memcpy(message, tmp, sizeof message);
    return -1;
}

const char *hg_error(void) { return message; }
void hg_clear_error(void) { message[0] = 0; }

void hg_fput_escaped(FILE *f, const char *s) {
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '\n') fputs("\\n", f);
        else if (c == '\t') fputs("\\t", f);
        else if (c == '\r') fputs("\\r", f);
        else if (c < 0x20 || c == 0x7f) fprintf(f, "\\x%02x", c);
        else fputc(c, f);
    }
}
