/* Finite-element analysis with CalculiX (ccx, which reads Abaqus decks): write an analysis
 * deck from a hex mesh and a small model description, run ccx under a time limit, read the
 * stresses back, and reduce them to per-element maximum principal stress.
 *
 * Knows nothing about what the mesh represents: the caller names element sets, node sets and
 * mesh_surfaces (mesh/mesh.h) and says which material, constraint or load goes on which.
 * Units are the caller's; the valve app uses mm, N, MPa (16 kPa = 0.016 MPa).
 *
 * Deck layout (hg_fea_write_deck): the mesh as hg_mesh_write_inp writes it (nodes, elements, every
 * set and surface, at most 16 entries per data line), then node surfaces for ties,
 * materials + *SOLID SECTION per element set, *BOUNDARY, *TIE, contact, an optional damped
 * *DYNAMIC pre-step (hg_fea_prestep), and the *STEP (*STATIC, optionally NLGEOM) with *DSLOAD
 * pressures and *EL PRINT (stress S per element set, to JOB.dat) / *NODE PRINT (U, to
 * JOB.dat) / optional *NODE FILE, *EL FILE (JOB.frd).
 * Face ids of pressure surfaces are Abaqus' (C3D8: 1 = 1-2-3-4, 2 = 5-8-7-6, 3 = 1-5-6-2,
 * 4 = 2-6-7-3, 5 = 3-7-8-4, 6 = 4-8-5-1); a positive pressure pushes against the face's
 * outward normal, i.e. into the element. */
#ifndef HG_MESH_FEA_H
#define HG_MESH_FEA_H
#include <stdbool.h>
#include <stdio.h>
#include "../mesh.h"

/* ---- model description ---------------------------------------------------------------- */
typedef enum { HG_FEA_NEO_HOOKE = 0, HG_FEA_LINEAR_ELASTIC = 1 } hg_fea_material_kind;

typedef struct hg_fea_material {
    const char *name;         /* material name in the deck */
    const char *elset;        /* element set it is assigned to (*SOLID SECTION) */
    hg_fea_material_kind kind;
    double c10, d1;           /* neo-Hooke W = C10 (I1bar - 3) + (J - 1)^2 / D1:
                                 shear modulus mu = 2 C10, bulk modulus K = 2 / D1; D1 > 0 */
    double young, poisson;    /* linear elastic */
    double density;           /* mass per volume (*DENSITY; 0: none); a damped pre-step needs it */
} hg_fea_material;

typedef struct hg_fea_fix {   /* zero displacement of dofs first..last (1..3) of a node set */
    const char *nset;
    int dof_first, dof_last;
} hg_fea_fix;

typedef struct hg_fea_pressure { /* uniform pressure on an element-face surface */
    const char *surface;
    double value;             /* > 0 pushes into the elements */
} hg_fea_pressure;

typedef struct hg_fea_contact { /* *CONTACT PAIR, TYPE=SURFACE TO SURFACE (penalty, linear,
                                  optional Coulomb friction: hg_fea_model.friction) */
    const char *slave, *master;   /* element-face surfaces */
} hg_fea_contact;

typedef struct hg_fea_tie {   /* nodes of a node set glued to an element-face surface */
    const char *slave_nset;
    const char *master_surface;
    double tolerance;         /* POSITION TOLERANCE (0: ccx's default) */
} hg_fea_tie;

typedef struct hg_fea_step {
    bool nlgeom;
    int max_increments;       /* INC= */
    double initial, period, min_inc, max_inc;  /* *STATIC data line */
    /* ccx's C_n (*CONTROLS, PARAMETERS=FIELD, FIELD=DISPLACEMENT): an iteration converges only
     * if the largest Newton correction is at most this times the increment's largest
     * displacement (besides the residual criterion, R_n 0.005, kept). 0: ccx's default, 0.01.
     * Where the correction shrinks only slowly while the residual is long met (near a limit
     * point, the tangent nearly singular) a looser C_n lets such an increment end. */
    double correction_tol;
} hg_fea_step;

/* A damped dynamic pre-step before the static step: *DYNAMIC (implicit, Hilber-Hughes-Taylor
 * alpha -0.3) with the static step's loads ramped from zero over `period` and then held for
 * `hold` (an *AMPLITUDE), and Rayleigh damping proportional to the mass, C = damping * M.
 * With damping well above twice the structure's lowest angular frequencies the motion is
 * overdamped and follows the quasi-static path, and the mass and damping terms keep the
 * Newton matrix positive definite where the static one is singular: it passes the limit
 * points (a thin shell loaded on its convex side snapping through) at which load-controlled
 * static increments stall. The static step then finds the equilibrium at the full load from
 * where the pre-step ended (it must end near it: Newton's basin at the full load is narrow);
 * the results printed are the static step's, a static equilibrium all the same. */
typedef struct hg_fea_prestep {
    bool on;
    double period;            /* ramp time (the time unit of density and damping) */
    double hold;              /* then at the full load for this long (>= 0): the damped motion
                                 settles near the equilibrium the static step starts from */
    double damping;           /* 1/time: Rayleigh mass-proportional coefficient (*DAMPING ALPHA) */
    double initial, max_inc;  /* first and largest increment */
    int max_increments;
} hg_fea_prestep;

typedef struct hg_fea_model {
    const char *heading;          /* NULL: "hexgrad FEA" */
    const char *elem_name;        /* Abaqus type of the hexes: C3D8I (NULL), C3D8, C3D8R */
    int n_materials;
    const hg_fea_material *materials;
    int n_fixes;
    const hg_fea_fix *fixes;
    int n_pressures;
    const hg_fea_pressure *pressures;
    int n_contacts;
    const hg_fea_contact *contacts;
    double contact_stiffness;     /* slope of the linear pressure-overclosure law (> 0) */
    double friction;              /* Coulomb coefficient of the contact pairs (0: frictionless) */
    double stick_slope;           /* tangential penalty slope while sticking (> 0 with friction) */
    int n_ties;
    const hg_fea_tie *ties;
    hg_fea_prestep prestep;       /* .on: the damped dynamic step before `step` (materials need density) */
    hg_fea_step step;
    /* element sets whose stresses go to JOB.dat (*EL PRINT, S); NULL: every material's set */
    int n_print_elsets;
    const char *const *print_elsets;
    bool print_displacements;     /* *NODE PRINT U for all nodes (set FEA_NALL) */
    int print_frequency;          /* print every n-th increment (0 or 1: all); ccx always
                                     prints the last increment of the step */
    bool frd;                     /* also *NODE FILE U and *EL FILE S to JOB.frd */
} hg_fea_model;

/* A static step as seen working here: NLGEOM, 100 increments, *STATIC 0.1, 1, 1e-5, 0.25. */
hg_fea_step hg_fea_step_default(void);

/* Checks the model against the mesh (sets and surfaces exist, materials valid with D1 > 0,
 * dofs in 1..3, step sane) and writes the deck to `path` (path.tmp then rename). Hexahedra
 * only. 0, or -1 with hg_error naming the problem. */
int hg_fea_write_deck(const hg_mesh *m, const hg_fea_model *model, const char *path);

/* ---- pre-check ------------------------------------------------------------------------ */
typedef struct hg_fea_elem_quality {
    int64_t elem;             /* 0-based index */
    long long id;             /* file id */
    double scaled_jacobian;   /* Verdict's; 1e30 for degenerate elements */
    const char *component;    /* first element set holding it ("" none) */
} hg_fea_elem_quality;

typedef struct hg_fea_mesh_check {
    int64_t n_inverted;       /* scaled Jacobian <= 0 */
    int64_t n_degenerate;     /* collapsed / flat: Verdict's 1e30 */
    int64_t n_poor;           /* 0 < scaled Jacobian < warn_below */
    double min_scaled_jacobian;   /* over the non-degenerate elements */
    int n_worst;
    hg_fea_elem_quality worst[5]; /* the lowest scaled Jacobians (degenerate first) */
} hg_fea_mesh_check;

/* Scaled Jacobian of every hex; fills *out. Returns 0 when the mesh can be analysed, -1 when
 * it holds inverted or degenerate elements (hg_error lists the worst five: id, component,
 * scaled Jacobian) or is not a hex mesh. */
int hg_fea_check_mesh(const hg_mesh *m, double warn_below, hg_fea_mesh_check *out);
/* "element 12 (leaflet1): 0.031, ..." for the warning / refusal lines. */
void hg_fea_print_worst(FILE *f, const hg_fea_mesh_check *c);

/* ---- running ccx ---------------------------------------------------------------------- */
/* The ccx executable: $CCX if set, else `ccx` searched on PATH. NULL when not found. The
 * returned string is static (thread-unsafe, valid until the next call). */
const char *hg_fea_find_ccx(void);

typedef struct hg_fea_run_result {
    int exit_status;          /* ccx's exit status; -1 when killed or not started */
    int signal;               /* the signal that ended it (0 none) */
    bool timed_out;           /* killed at the time limit */
    bool stopped_at_cutback;  /* killed at the watched increment's first cut-back */
    double seconds;           /* wall-clock run time */
    char log_tail[2048];      /* last lines of JOB.log (ccx's stdout + stderr) */
} hg_fea_run_result;

/* Runs `ccx -i job` in `dir` (job = deck name without .inp), stdout and stderr to
 * dir/job.log, killing it (its whole process group) after time_limit seconds (<= 0: no
 * limit). An earlier dir/job.sta is removed first: the one read after the run is this run's.
 * Returns 0 when ccx ran and exited 0, -1 otherwise (hg_error says why: not found, exit
 * status, signal, time limit, each with the log's last lines in res->log_tail). */
int hg_fea_run_ccx(const char *dir, const char *job, double time_limit, hg_fea_run_result *res);

/* The same, watching dir/job.sta while ccx runs (about once a second): at the first failed
 * attempt (cut-back) of increment `increment` of step `step` (1-based) ccx is killed, and
 * res->stopped_at_cutback says so (the return is -1, hg_error naming the increment). For a
 * caller with a better next move than ccx's smaller increments: an increment that starts a
 * step from another step's end state and fails there will not be rescued by cutting it.
 * step 0: no watch (hg_fea_run_ccx). */
int hg_fea_run_ccx_watch(const char *dir, const char *job, double time_limit, int step, int increment,
                         hg_fea_run_result *res);

/* ---- reading results ------------------------------------------------------------------ */
/* The increments in JOB.sta (every step): counts, and the step and times of the last one (its
 * step time over the step's period: the fraction of that step done). 0, or -1 (unreadable; an
 * empty table gives 0 increments, last_step 0). */
typedef struct hg_fea_sta {
    int n_increments;         /* converged increments listed */
    int n_attempts_max;       /* largest attempt number of an increment (cutbacks + 1) */
    int n_iterations;         /* total equilibrium iterations of the converged increments */
    int n_cutbacks;           /* attempts that did not converge (ATT column "1U", "2U", ...) */
    int last_step;            /* step (1-based) of the last converged increment; 0: none */
    int n_increments_last;    /* converged increments of that step */
    double step_time;         /* step time of the last increment */
    double total_time;        /* total time of the last increment (the time .dat blocks carry) */
} hg_fea_sta;
int hg_fea_read_sta(const char *path, hg_fea_sta *out);
/* Does the .sta at path list a failed attempt of increment `increment` of step `step`? false
 * also when it cannot be read (not written yet). */
bool hg_fea_sta_cut_back(const char *path, int step, int increment);

/* Stresses at integration points from the *EL PRINT blocks of JOB.dat ("stresses (elem,
 * integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set X and time T"). For every element of `m`
 * (matched by file id) the values of the last time printed are kept:
 *   max_principal[e]  largest eigenvalue over its integration points (NAN: none printed)
 *   von_mises[e]      largest von Mises stress over its integration points (may be NULL)
 *   mean_stress[6e..] integration-point mean of sxx,syy,szz,sxy,sxz,syz (may be NULL)
 * *time = the last time read, *n_points = integration points read at that time.
 * 0, or -1 (unreadable, malformed line: "file:line: what"; no stress block at all). */
int hg_fea_read_dat_stress(const char *path, const hg_mesh *m, double *max_principal,
                           double *von_mises, double *mean_stress, double *time,
                           int64_t *n_points);
/* Node displacements of the last *NODE PRINT U block ("displacements (vx,vy,vz) for set X and
 * time T"): u[3v..] for every node of m (0 where none printed). 0, or -1. */
int hg_fea_read_dat_displacements(const char *path, const hg_mesh *m, double *u, double *time);

/* Largest eigenvalue of the symmetric tensor s = (sxx, syy, szz, sxy, sxz, syz), the order
 * of ccx's .dat (cyclic Jacobi rotations to machine precision). */
double hg_fea_max_principal(const double s[6]);
/* All three eigenvalues, descending. */
void hg_fea_principal(const double s[6], double eig[3]);
double hg_fea_von_mises(const double s[6]);

/* Percentile (0..100, linear interpolation as numpy.percentile) of values[ids[i]] (ids NULL:
 * values[0..n)), NAN values skipped; NAN when none. */
double hg_fea_percentile(const double *values, const int64_t *ids, int64_t n, double pct);

/* The mesh with cell arrays (each n_elems values; NAN allowed) and an optional point array
 * "displacement" (n_nodes x 3, NULL: none) as a .vtu for ParaView (binary; the component array and its legend). */
int hg_fea_write_result_vtu(const hg_mesh *m, const char *path, int n_cell, const char *const *names,
                            const double *const *cell_values, const double *displacement);

#endif
