/* Atomic output files: write under a temporary name in the same folder, then rename over the
 * target, so a crash, a full disk or a kill leaves either the old file or the new one, never a
 * torn one. Every message names the target file. */
#ifndef HG_ATOMIC_FILE_H
#define HG_ATOMIC_FILE_H
#include <stdio.h>

typedef struct hg_afile {
    FILE *f;             /* write here */
    char tmp[4200];      /* "<path>.tmp" */
    char path[4096];
} hg_afile;

/* Open "<path>.tmp" for writing (mode "w" or "wb"). Returns a->f, or NULL (hg_error set). */
FILE *hg_afile_open(hg_afile *a, const char *path, const char *mode);
/* Flush, fsync, close, rename into place. On any failure the temporary is removed and the
 * old file (if any) is untouched. 0 or -1 (hg_error). */
int hg_afile_commit(hg_afile *a);
/* Close and remove the temporary (after a failed write). */
void hg_afile_abort(hg_afile *a);
/* Move a finished temporary file (written by another library) into place, fsynced first:
 * 0 or -1 (the temporary is removed on failure). */
int hg_commit_tmp(const char *tmp, const char *path);
/* The whole text (a trailing newline is not added) atomically. 0 or -1. */
int hg_write_text_atomic(const char *path, const char *text);

#endif
