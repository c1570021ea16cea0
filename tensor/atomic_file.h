/* Output files, the one mechanism every writer uses.
 *
 * Atomic files: write under "<path>.tmp" in the same folder, then rename over the target, so a
 * crash, a full disk or a kill leaves either the old file or the new one, never a torn one.
 * The temporary is created exclusively (O_CREAT | O_EXCL | O_NOFOLLOW: a link or file planted
 * at that name is never followed; a stale one of ours is removed first) and fsync'ed before the
 * rename. Outputs are regular files only: a target that exists and is not one (a symbolic link,
 * a device, a FIFO, a socket, a folder) is refused, not replaced. Every message names the
 * target file.
 *
 * Output sets: between hg_outset_begin() and hg_outset_commit() every atomic file of the
 * process is written completely (fsync'ed) under its temporary name but renamed into place only
 * by hg_outset_commit(), all at once; hg_outset_abort() removes them all. A command whose
 * outputs belong together (a mesh, its .vtu and its preview) thus leaves all of them or none.
 *
 * Signals: hg_cleanup_on_signals() makes SIGTERM, SIGINT and SIGHUP remove every temporary of
 * the process (files being written, files of an open set, temporary folders, output folders
 * just created and still empty), and end the child processes registered with
 * hg_signal_child_add (e.g. a solver run in its own process group, which neither the
 * terminal's Ctrl-C nor a kill of this process reaches), then end the process by the same
 * signal. */
#ifndef HG_ATOMIC_FILE_H
#define HG_ATOMIC_FILE_H
#include <stdbool.h>
#include <stdio.h>

typedef struct hg_afile {
    FILE *f;             /* write here */
    char tmp[4200];      /* "<path>.tmp" */
    char path[4096];
    struct hg_tmp_entry *reg; /* its entry among the process's temporaries */
} hg_afile;

/* Open "<path>.tmp" for writing (mode "w" or "wb"). Returns a->f, or NULL (hg_error set). */
FILE *hg_afile_open(hg_afile *a, const char *path, const char *mode);
/* Flush, fsync, close, rename into place (inside an output set: at hg_outset_commit). On any
 * failure the temporary is removed and the old file (if any) is untouched. 0 or -1. */
int hg_afile_commit(hg_afile *a);
/* Close and remove the temporary (after a failed write). */
void hg_afile_abort(hg_afile *a);
/* The whole text (a trailing newline is not added) atomically. 0 or -1. */
int hg_write_text_atomic(const char *path, const char *text);
/* 0 when path does not exist or is a regular file; else -1 naming what it is. */
int hg_check_replaceable(const char *path);

/* An append-only log (not atomic: rows are added as they come): a regular file opened without
 * following a link, created when missing, emptied first when `truncate`. NULL + hg_error. */
FILE *hg_open_log(const char *path, bool truncate);

/* Output sets (see above). begin: -1 if one is open already. commit: every target is checked
 * first (none renamed if one is refused), then all are renamed; 0, or -1 when a rename failed
 * all the same (rename(2) within a folder: practically never; those not yet renamed are then
 * removed, those renamed stay). Both end the set. */
int hg_outset_begin(void);
int hg_outset_commit(void);
void hg_outset_abort(void);

/* A temporary folder "<target>.tmp.XXXXXX" beside target (mode 0700, removed with everything
 * in it on a signal or by hg_tmpdir_abort); its name into out. 0 or -1. */
int hg_tmpdir_create(const char *target, char *out, size_t n);
/* Rename the folder to target (which must be absent or an empty folder). 0 or -1; on failure
 * the folder is left for the caller to abort. */
int hg_tmpdir_commit(const char *tmpdir, const char *target);
void hg_tmpdir_abort(const char *tmpdir);
/* A folder a command has just created for its outputs: on a signal it is removed if empty
 * (after the temporaries in it). forget: it stays (the command ended). 0 or -1. */
int hg_new_dir_register(const char *dir);
void hg_new_dir_forget(const char *dir);
/* mkdir -p: dir and its missing parents (mode 0777 before the umask). 0, or -1 with errno set
 * (ENOTDIR when dir or a parent is something else). */
int hg_mkdirs(const char *dir);
/* Remove path and, if it is a folder, everything below it (links are removed, not followed). */
void hg_remove_tree(const char *path);

/* Install the SIGTERM / SIGINT / SIGHUP handler (see above) and ignore SIGXFSZ (a file-size
 * limit then fails the write with a message instead of killing the process). 0 or -1. */
int hg_cleanup_on_signals(void);
/* A child process for that cleanup to end: kill(target, sig), target as for kill(2) (a pid, or
 * -pgid for a process group); remove it when it has been waited for. A forked child starts
 * with none of its parent's. 0, or -1 when 64 are registered already. */
int hg_signal_child_add(int target, int sig);
void hg_signal_child_remove(int target);

#endif
