#include "atomic_file.h"
#include "error.h"
#include <errno.h>
#include <fcntl.h>
#include <string.h>
#include <unistd.h>

FILE *hg_afile_open(hg_afile *a, const char *path, const char *mode) {
    a->f = NULL;
    if ((size_t)snprintf(a->path, sizeof a->path, "%s", path) >= sizeof a->path ||
        (size_t)snprintf(a->tmp, sizeof a->tmp, "%s.tmp", path) >= sizeof a->tmp) {
        hg_fail("%s: path too long", path);
        return NULL;
    }
    a->f = fopen(a->tmp, mode);
    if (!a->f) hg_fail("%s: cannot write: %s", path, strerror(errno));
    return a->f;
}

void hg_afile_abort(hg_afile *a) {
    if (a->f) fclose(a->f);
    a->f = NULL;
    unlink(a->tmp);
}

static int rename_into_place(const char *tmp, const char *path) {
    if (rename(tmp, path) == 0) return 0;
    int e = errno;
    unlink(tmp);
    return hg_fail("%s: cannot move the written file into place: %s", path, strerror(e));
}

int hg_commit_tmp(const char *tmp, const char *path) {
    /* Another library wrote and closed tmp without fsync: flush it to disk first, so the
     * rename cannot land before the data (a crash would leave an empty file in place). */
    int fd = open(tmp, O_RDONLY);
    if (fd < 0 || fsync(fd) != 0) {
        int e = errno;
        if (fd >= 0) close(fd);
        unlink(tmp);
        return hg_fail("%s: the written file cannot be flushed: %s", path, strerror(e));
    }
    close(fd);
    return rename_into_place(tmp, path);
}

int hg_afile_commit(hg_afile *a) {
    if (!a->f) return hg_fail("%s: not open", a->path);
    int bad = ferror(a->f) || fflush(a->f) != 0 || fsync(fileno(a->f)) != 0;
    int e = errno;
    bad |= fclose(a->f) != 0;
    a->f = NULL;
    if (bad) {
        unlink(a->tmp);
        return hg_fail("%s: write failed (disk full?): %s", a->path, strerror(e ? e : errno));
    }
    return rename_into_place(a->tmp, a->path);
}

int hg_write_text_atomic(const char *path, const char *text) {
    hg_afile a;
    if (!text) return hg_fail("%s: nothing to write (out of memory)", path);
    if (!hg_afile_open(&a, path, "w")) return -1;
    size_t n = strlen(text);
    if (fwrite(text, 1, n, a.f) != n) {
        hg_afile_abort(&a);
        return hg_fail("%s: write failed (disk full?)", path);
    }
    return hg_afile_commit(&a);
}
