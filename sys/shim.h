/* Handles that PETSc or MPI define as macros, which bindgen cannot see.
 * Under OpenMPI MPI_Comm is a pointer and MPI_COMM_SELF a macro over a global
 * struct; under MPICH it is an int. These functions hide the difference. */
#ifndef MPSPH_SHIM_H
#define MPSPH_SHIM_H
#include <petscsys.h>
MPI_Comm mpsph_comm_self(void);
MPI_Comm mpsph_comm_world(void);
/* MPI_Abort on PETSC_COMM_WORLD: after an error on one rank the others can hang. */
int mpsph_abort(int code);
/* Sum-reductions over PETSC_COMM_WORLD (MPI_DOUBLE / MPI_LONG_LONG are macros too). */
int mpsph_allreduce_sum_f64(double *inout, int n);
int mpsph_allreduce_max_f64(double *inout, int n);
int mpsph_allreduce_sum_i64(long long *inout, int n);
/* The MPI handles PetscSF calls take (macros under OpenMPI). */
MPI_Datatype mpsph_mpi_double(void);
MPI_Datatype mpsph_mpiu_int(void);
MPI_Op mpsph_mpi_replace(void);
MPI_Op mpsph_mpi_max(void);
/* n contiguous doubles as one MPI datatype, committed (free with mpsph_type_free). */
int mpsph_type_f64_block(int n, MPI_Datatype *t);
int mpsph_type_free(MPI_Datatype *t);
/* PetscFree is a macro: frees what PETSc allocated for us (PetscCommBuildTwoSided). */
int mpsph_petsc_free(void *p);
#endif
