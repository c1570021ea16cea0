#include "atomic_file.h"
#include "error.h"
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

/* ---- the registry of temporaries --------------------------------------------------------
 * A list of entries that only grows (an entry is reused, never freed), so that the signal
 * handler can walk it at any moment without a lock: it reads `state` first and acts only on
 * live entries, whose names are written before their state is published. */
enum { T_FREE, T_WRITING, T_PENDING, T_DIR, T_NEW_DIR };
typedef struct hg_tmp_entry {
    struct hg_tmp_entry *_Atomic next;
    _Atomic int state;
    char tmp[4200];
    char path[4096];
} hg_tmp_entry;

static hg_tmp_entry *_Atomic registry;
static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
/* the open output set: its pending entries in the order they were completed */
static bool outset_open;
static hg_tmp_entry **pending;
static size_t n_pending, cap_pending;
/* set by the handler (the signal), and by an output set while it renames */
static _Atomic int dying, committing;

/* An entry for tmp -> path in `state`; NULL + message when path is already being written by
 * this process (the same output twice in one command). Caller holds the lock. */
static hg_tmp_entry *registry_add(const char *tmp, const char *path, int state) {
    hg_tmp_entry *free_one = NULL;
    for (hg_tmp_entry *e = atomic_load(&registry); e; e = atomic_load(&e->next)) {
        int s = atomic_load(&e->state);
        if (s == T_FREE) { if (!free_one) free_one = e; }
        else if (!strcmp(e->path, path)) {
            hg_fail("%s: written twice by one command (two outputs with the same name)", path);
            return NULL;
        }
    }
    hg_tmp_entry *e = free_one;
    if (!e) {
        e = calloc(1, sizeof *e);
        if (!e) { hg_fail("%s: out of memory", path); return NULL; }
    }
    snprintf(e->tmp, sizeof e->tmp, "%s", tmp);
    snprintf(e->path, sizeof e->path, "%s", path);
    atomic_store(&e->state, state);
    if (!free_one) { /* publish a new entry at the head, fully written */
        atomic_store(&e->next, atomic_load(&registry));
        atomic_store(&registry, e);
    }
    return e;
}

static void registry_release(hg_tmp_entry *e) {
    if (e) atomic_store(&e->state, T_FREE);
}

/* ---- removal (async-signal-safe: system calls and string functions only) -------------- */

struct dirent64_raw { uint64_t ino; int64_t off; unsigned short reclen; unsigned char type; char name[]; };

static void remove_tree_at(int dirfd, const char *name, int depth) {
    if (unlinkat(dirfd, name, 0) == 0 || errno == ENOENT || depth > 16) return;
    int fd = openat(dirfd, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
    if (fd < 0) return;
    char buf[4096] __attribute__((aligned(8)));
    long n;
    while ((n = syscall(SYS_getdents64, fd, buf, sizeof buf)) > 0)
        for (long off = 0; off < n;) {
            struct dirent64_raw *d = (struct dirent64_raw *)(buf + off);
            if (strcmp(d->name, ".") && strcmp(d->name, "..")) remove_tree_at(fd, d->name, depth + 1);
            off += d->reclen;
        }
    close(fd);
    unlinkat(dirfd, name, AT_REMOVEDIR);
}

void hg_remove_tree(const char *path) { remove_tree_at(AT_FDCWD, path, 0); }

int hg_mkdirs(const char *dir) {
    char buf[4096];
    size_t n = strlen(dir);
    if (n == 0 || n >= sizeof buf) { errno = ENAMETOOLONG; return -1; }
    memcpy(buf, dir, n + 1);
    for (size_t k = 1; k <= n; k++) {
        if (buf[k] == '/' || buf[k] == '\0') {
            char c = buf[k];
            buf[k] = '\0';
            if (mkdir(buf, 0777) != 0 && errno != EEXIST) return -1;
            buf[k] = c;
        }
    }
    struct stat st;
    if (stat(dir, &st) != 0) return -1;
    if (!S_ISDIR(st.st_mode)) { errno = ENOTDIR; return -1; }
    return 0;
}

/* One pass over the registry; whether a temporary (file or folder) is still there. */
static bool remove_temporaries_once(void) {
    bool left = false;
    for (hg_tmp_entry *e = atomic_load(&registry); e; e = atomic_load(&e->next)) {
        int s = atomic_load(&e->state);
        if (s == T_WRITING || s == T_PENDING) unlink(e->tmp);
        else if (s == T_DIR) remove_tree_at(AT_FDCWD, e->tmp, 0);
        else if (s == T_NEW_DIR) rmdir(e->tmp); /* (after the files in it: newer entries come first) */
        if ((s == T_WRITING || s == T_PENDING || s == T_DIR) && access(e->tmp, F_OK) == 0) left = true;
    }
    return left;
}

/* Other threads run on while the handler does this: they may create a registered file, or
 * add one to a temporary folder, after the pass went by. So pass again while any is left. */
static void remove_all_temporaries(void) {
    for (int k = 0; k < 1000 && remove_temporaries_once(); k++) {}
}

/* ---- child processes the cleanup ends ----------------------------------------------------
 * Slots of (owner, target, signal), claimed with a compare-and-swap on `owner`: the handler
 * reads them without a lock. The owner's pid is kept because a forked child inherits the
 * table: it must end its own children, not its siblings. */
enum { N_CHILD_SLOTS = 64 };
static struct { _Atomic int owner, target, sig; } child_slots[N_CHILD_SLOTS];

int hg_signal_child_add(int target, int sig) {
    int me = (int)getpid();
    for (int k = 0; k < N_CHILD_SLOTS; k++) {
        int owner = atomic_load(&child_slots[k].owner);
        if (owner && owner != me) { /* inherited from the parent: not ours, the slot is free */
            if (!atomic_compare_exchange_strong(&child_slots[k].owner, &owner, 0)) continue;
            owner = 0;
        }
        if (owner) continue;
        atomic_store(&child_slots[k].target, 0);   /* not live until target is set */
        if (!atomic_compare_exchange_strong(&child_slots[k].owner, &owner, me)) continue;
        atomic_store(&child_slots[k].sig, sig);
        atomic_store(&child_slots[k].target, target);
        return 0;
    }
    return hg_fail("more than %d child processes to end on a signal", N_CHILD_SLOTS);
}

void hg_signal_child_remove(int target) {
    int me = (int)getpid();
    for (int k = 0; k < N_CHILD_SLOTS; k++)
        if (atomic_load(&child_slots[k].owner) == me && atomic_load(&child_slots[k].target) == target) {
            atomic_store(&child_slots[k].target, 0);
            atomic_store(&child_slots[k].owner, 0);
        }
}

static void end_children(void) {
    int me = (int)getpid();
    for (int k = 0; k < N_CHILD_SLOTS; k++) {
        int target = atomic_load(&child_slots[k].target);
        if (target && atomic_load(&child_slots[k].owner) == me) kill(target, atomic_load(&child_slots[k].sig));
    }
}

/* Inside the handler the signal is blocked: raised again, it ends the process (default
 * action) as soon as the handler returns. Outside, it ends it at once. */
static void die_of(int sig) {
    end_children();
    remove_all_temporaries();
    signal(sig, SIG_DFL);
    raise(sig);
}

/* An output set that is renaming its files finishes first (it sees `dying` and ends the
 * process itself); otherwise the temporaries go now. */
static void on_signal(int sig) {
    atomic_store(&dying, sig);
    if (atomic_load(&committing)) return;
    die_of(sig);
}

int hg_cleanup_on_signals(void) {
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    const int sigs[3] = {SIGTERM, SIGINT, SIGHUP};
    for (int k = 0; k < 3; k++) sigaddset(&sa.sa_mask, sigs[k]);
    for (int k = 0; k < 3; k++)
        if (sigaction(sigs[k], &sa, NULL)) return hg_fail("cannot install a signal handler: %s", strerror(errno));
    signal(SIGXFSZ, SIG_IGN);
    return 0;
}

/* ---- atomic files ----------------------------------------------------------------------- */

static const char *kind_of(mode_t m) {
    return S_ISLNK(m) ? "symbolic link" : S_ISDIR(m) ? "folder" : S_ISCHR(m) ? "character device"
         : S_ISBLK(m) ? "block device" : S_ISFIFO(m) ? "FIFO" : S_ISSOCK(m) ? "socket" : "special file";
}

int hg_check_replaceable(const char *path) {
    struct stat st;
    if (lstat(path, &st) != 0) return errno == ENOENT ? 0 : hg_fail("%s: cannot check: %s", path, strerror(errno));
    if (S_ISREG(st.st_mode)) return 0;
    return hg_fail("%s: is a %s, not a regular file: not replaced", path, kind_of(st.st_mode));
}

/* Create tmp exclusively (a stale regular file or link of that name is removed first, never
 * followed). An fd or -1 + message naming path. */
static int create_exclusive(const char *tmp, const char *path) {
    struct stat st;
    if (lstat(tmp, &st) == 0) {
        if (S_ISDIR(st.st_mode)) return hg_fail("%s: its temporary %s is a folder", path, tmp);
        unlink(tmp);
    }
    int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0666);
    if (fd < 0) return hg_fail("%s: cannot write: %s", path, strerror(errno));
    return fd;
}

FILE *hg_afile_open(hg_afile *a, const char *path, const char *mode) {
    a->f = NULL;
    a->reg = NULL;
    if ((size_t)snprintf(a->path, sizeof a->path, "%s", path) >= sizeof a->path ||
        (size_t)snprintf(a->tmp, sizeof a->tmp, "%s.tmp", path) >= sizeof a->tmp) {
        hg_fail("%s: path too long", path);
        return NULL;
    }
    if (hg_check_replaceable(path)) return NULL;
    pthread_mutex_lock(&registry_lock);
    a->reg = registry_add(a->tmp, a->path, T_WRITING);
    pthread_mutex_unlock(&registry_lock);
    if (!a->reg) return NULL;
    int fd = create_exclusive(a->tmp, path);
    if (fd >= 0 && !(a->f = fdopen(fd, mode))) {
        hg_fail("%s: cannot write: %s", path, strerror(errno));
        close(fd);
        unlink(a->tmp);
    }
    if (!a->f) {
        registry_release(a->reg);
        a->reg = NULL;
    }
    return a->f;
}

void hg_afile_abort(hg_afile *a) {
    if (a->f) fclose(a->f);
    a->f = NULL;
    unlink(a->tmp);
    registry_release(a->reg);
    a->reg = NULL;
}

static void sync_dir_of(const char *path) {
    char dir[4096];
    const char *slash = strrchr(path, '/');
    if (!slash) snprintf(dir, sizeof dir, ".");
    else snprintf(dir, sizeof dir, "%.*s", slash > path ? (int)(slash - path) : 1, path);
    int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd >= 0) {
        fsync(fd);
        close(fd);
    }
}

static int rename_into_place(const char *tmp, const char *path) {
    if (hg_check_replaceable(path)) {
        unlink(tmp);
        return -1;
    }
    if (rename(tmp, path) == 0) return 0;
    int e = errno;
    unlink(tmp);
    return hg_fail("%s: cannot move the written file into place: %s", path, strerror(e));
}

int hg_afile_commit(hg_afile *a) {
    if (!a->f) return hg_fail("%s: not open", a->path);
    errno = 0;
    int bad = ferror(a->f) || fflush(a->f) != 0 || fsync(fileno(a->f)) != 0;
    int e = errno;
    bad |= fclose(a->f) != 0;
    if (!e) e = errno;
    a->f = NULL;
    if (bad) {
        unlink(a->tmp);
        registry_release(a->reg);
        a->reg = NULL;
        return hg_fail("%s: write failed (disk full?): %s", a->path, strerror(e ? e : EIO));
    }
    pthread_mutex_lock(&registry_lock);
    bool deferred = outset_open;
    if (deferred) {
        if (n_pending == cap_pending) {
            size_t cap = cap_pending ? 2 * cap_pending : 16;
            hg_tmp_entry **p = realloc(pending, cap * sizeof *p);
            if (!p) {
                pthread_mutex_unlock(&registry_lock);
                hg_afile_abort(a);
                return hg_fail("%s: out of memory", a->path);
            }
            pending = p, cap_pending = cap;
        }
        atomic_store(&a->reg->state, T_PENDING);
        pending[n_pending++] = a->reg;
    }
    pthread_mutex_unlock(&registry_lock);
    if (deferred) { a->reg = NULL; return 0; }
    int rc = rename_into_place(a->tmp, a->path);
    if (rc == 0) sync_dir_of(a->path);
    registry_release(a->reg);
    a->reg = NULL;
    return rc;
}

int hg_write_text_atomic(const char *path, const char *text) {
    hg_afile a;
    if (!text) return hg_fail("%s: nothing to write (out of memory)", path);
    if (!hg_afile_open(&a, path, "w")) return -1;
    size_t n = strlen(text);
    if (fwrite(text, 1, n, a.f) != n) {
        int e = errno;
        hg_afile_abort(&a);
        return hg_fail("%s: write failed (disk full?): %s", path, strerror(e ? e : EIO));
    }
    return hg_afile_commit(&a);
}

FILE *hg_open_log(const char *path, bool truncate) {
    struct stat st;
    if (lstat(path, &st) == 0 && !S_ISREG(st.st_mode)) {
        hg_fail("%s: is a %s, not a regular file: not written", path, kind_of(st.st_mode));
        return NULL;
    }
    int fd = open(path, O_WRONLY | O_CREAT | O_APPEND | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, 0666);
    if (fd < 0) { hg_fail("%s: cannot write: %s", path, strerror(errno)); return NULL; }
    if (fstat(fd, &st) || !S_ISREG(st.st_mode) || (truncate && ftruncate(fd, 0))) {
        hg_fail("%s: not a regular file, or cannot be emptied: not written", path);
        close(fd);
        return NULL;
    }
    fcntl(fd, F_SETFL, O_APPEND);
    FILE *f = fdopen(fd, "a");
    if (!f) { hg_fail("%s: cannot write: %s", path, strerror(errno)); close(fd); }
    return f;
}

/* ---- output sets -------------------------------------------------------------------------- */

int hg_outset_begin(void) {
    pthread_mutex_lock(&registry_lock);
    bool was = outset_open;
    outset_open = true;
    n_pending = 0;
    pthread_mutex_unlock(&registry_lock);
    return was ? hg_fail("an output set is open already") : 0;
}

static void outset_end(size_t from) {
    for (size_t i = from; i < n_pending; i++) unlink(pending[i]->tmp);
    for (size_t i = 0; i < n_pending; i++) registry_release(pending[i]);
    n_pending = 0;
    outset_open = false;
    free(pending);
    pending = NULL;
    cap_pending = 0;
}

void hg_outset_abort(void) {
    pthread_mutex_lock(&registry_lock);
    outset_end(0);
    pthread_mutex_unlock(&registry_lock);
}

int hg_outset_commit(void) {
    pthread_mutex_lock(&registry_lock);
    int rc = 0;
    size_t i = 0;
    atomic_store(&committing, 1);
    /* every target is checked before the first rename, so that a refusal renames nothing */
    for (size_t k = 0; k < n_pending && rc == 0; k++) rc = hg_check_replaceable(pending[k]->path);
    if (rc == 0 && !atomic_load(&dying)) /* a signal now waits until the whole set is in place */
        for (; i < n_pending && rc == 0; i++) rc = rename_into_place(pending[i]->tmp, pending[i]->path);
    for (size_t k = 0; k < i && rc == 0; k++)
        if (k == 0 || strcmp(pending[k]->path, pending[k - 1]->path)) sync_dir_of(pending[k]->path);
    outset_end(i);
    atomic_store(&committing, 0);
    int sig = atomic_load(&dying);
    pthread_mutex_unlock(&registry_lock);
    if (sig) {
        die_of(sig);
        _exit(128 + sig);
    }
    return rc;
}

/* ---- temporary folders ------------------------------------------------------------------ */

int hg_tmpdir_create(const char *target, char *out, size_t n) {
    size_t len = strlen(target);
    while (len > 1 && target[len - 1] == '/') len--;
    if ((size_t)snprintf(out, n, "%.*s.tmp.XXXXXX", (int)len, target) >= n) return hg_fail("%s: path too long", target);
    pthread_mutex_lock(&registry_lock); /* created and registered before a signal can see it */
    int err = mkdtemp(out) ? 0 : errno;
    hg_tmp_entry *e = err ? NULL : registry_add(out, out, T_DIR);
    pthread_mutex_unlock(&registry_lock);
    if (err) return hg_fail("%.*s: cannot create a temporary folder beside it: %s", (int)len, target, strerror(err));
    if (!e) { rmdir(out); return -1; }
    return 0;
}

static void tmpdir_release(const char *tmpdir) {
    for (hg_tmp_entry *e = atomic_load(&registry); e; e = atomic_load(&e->next)) {
        int s = atomic_load(&e->state);
        if ((s == T_DIR || s == T_NEW_DIR) && !strcmp(e->tmp, tmpdir)) registry_release(e);
    }
}

int hg_new_dir_register(const char *dir) {
    pthread_mutex_lock(&registry_lock);
    hg_tmp_entry *e = registry_add(dir, dir, T_NEW_DIR);
    pthread_mutex_unlock(&registry_lock);
    return e ? 0 : -1;
}

void hg_new_dir_forget(const char *dir) {
    pthread_mutex_lock(&registry_lock);
    tmpdir_release(dir);
    pthread_mutex_unlock(&registry_lock);
}

int hg_tmpdir_commit(const char *tmpdir, const char *target) {
    struct stat st;
    if (lstat(target, &st) == 0 && !S_ISDIR(st.st_mode))
        return hg_fail("%s: is a %s, not a folder: not replaced", target, kind_of(st.st_mode));
    pthread_mutex_lock(&registry_lock);
    int rc = rename(tmpdir, target) ? errno : 0;
    if (!rc) tmpdir_release(tmpdir);
    pthread_mutex_unlock(&registry_lock);
    if (rc) return hg_fail("%s: cannot move the written folder into place: %s", target,
                           rc == ENOTEMPTY || rc == EEXIST ? "it is not empty" : strerror(rc));
    sync_dir_of(target);
    return 0;
}

void hg_tmpdir_abort(const char *tmpdir) {
    hg_remove_tree(tmpdir);
    pthread_mutex_lock(&registry_lock);
    tmpdir_release(tmpdir);
    pthread_mutex_unlock(&registry_lock);
}
