import platform

from rig import memory


def test_glibc_takes_the_one_arena_setting_and_other_libraries_are_left_alone():
    glibc = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
    assert memory.share_one_allocator_arena() is glibc
    assert isinstance(memory.return_freed_memory(), bool)
