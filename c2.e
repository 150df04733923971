/dev/fd/3: line 170: scenegen: command not found
