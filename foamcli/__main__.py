from .cli import main

if __name__ == "__main__":      # not when a spawned process (a farm worker) imports it
    main()
