/* nonewsys: run a command with the system calls proot 5.1 cannot translate answered ENOSYS.
 *
 *   nonewsys CMD [ARG...]
 *
 * proot (the user-space chroot the Arm lane runs qemu-user under) rewrites the paths of the system
 * calls it knows. It predates statx, faccessat2, openat2 and clone3, and passes them through
 * untranslated: a static qemu 10 built on a recent glibc calls statx first, so `stat` inside the tree
 * would look at the host's files. Answered ENOSYS, glibc and qemu fall back to fstatat, faccessat,
 * openat and clone, which proot does translate. The filter is inherited by every child (proot, qemu,
 * the emulated Python and its worker processes) and cannot be lifted (no_new_privs).
 *
 * x86_64 only (the lane's host); any other architecture's calls pass unchanged. */
#include <errno.h>
#include <linux/audit.h>
#include <linux/filter.h>
#include <linux/seccomp.h>
#include <stddef.h>
#include <stdio.h>
#include <sys/prctl.h>
#include <unistd.h>

/* x86_64 numbers (asm/unistd_64.h) of the calls proot 5.1 does not know */
static const unsigned int untranslated[] = {
    332, /* statx */
    435, /* clone3 */
    437, /* openat2 */
    439, /* faccessat2 */
};
#define N_CALLS (sizeof untranslated / sizeof untranslated[0])

int main(int argc, char **argv)
{
    /* load arch; not x86_64 -> allow; load nr; one (jeq -> ENOSYS) pair per call; allow */
    struct sock_filter prog[4 + 2 * N_CALLS + 1];
    unsigned int n = 0;

    if (argc < 2) {
        fprintf(stderr, "usage: nonewsys CMD [ARG...]\n");
        return 2;
    }
    prog[n++] = (struct sock_filter)BPF_STMT(BPF_LD | BPF_W | BPF_ABS, offsetof(struct seccomp_data, arch));
    prog[n++] = (struct sock_filter)BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, AUDIT_ARCH_X86_64, 1, 0);
    prog[n++] = (struct sock_filter)BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ALLOW);
    prog[n++] = (struct sock_filter)BPF_STMT(BPF_LD | BPF_W | BPF_ABS, offsetof(struct seccomp_data, nr));
    for (unsigned int i = 0; i < N_CALLS; i++) {
        prog[n++] = (struct sock_filter)BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, untranslated[i], 0, 1);
        prog[n++] = (struct sock_filter)BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ERRNO | (ENOSYS & SECCOMP_RET_DATA));
    }
    prog[n++] = (struct sock_filter)BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ALLOW);

    struct sock_fprog fprog = {.len = (unsigned short)n, .filter = prog};
    if (prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0) {
        perror("nonewsys: no_new_privs");
        return 2;
    }
    if (prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, &fprog) != 0) {
        perror("nonewsys: seccomp filter");
        return 2;
    }
    execvp(argv[1], argv + 1);
    fprintf(stderr, "nonewsys: cannot run %s: ", argv[1]);
    perror(NULL);
    return 127;
}
